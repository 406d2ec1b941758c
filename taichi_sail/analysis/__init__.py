"""What is computed from ensembles: arrival statistics, design sweeps, polars (and the disk
cache of the autopilot's polar data), and throughput benchmarks."""
