"""The autopilot: its settings, the polar data it reads, and its NumPy form (the kernel form
runs inside the Taichi engine's step)."""
