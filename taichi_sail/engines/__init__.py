"""The engines that advance ensembles: the shared API (``api``), the Taichi runtime and
kernels, and the independent NumPy engine (the oracle and baseline)."""
