"""The model: physical constants, boat and wind parameters, the wind, and the dynamics
(the NumPy form of every force and moment). It imports nothing else of the package."""
