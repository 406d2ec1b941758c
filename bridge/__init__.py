"""MAVLink bridge: one simulated sailboat (the Taichi engine, an ensemble of one) as an
ArduPilot Rover sailboat that ground stations and scripts connect to (docs/bridge.md)."""
