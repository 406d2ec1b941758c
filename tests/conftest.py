"""Shared fixtures: Taichi on the CPU in f64 (the suite never needs a GPU)."""

from pathlib import Path

import numpy as np
import pytest

DATA = Path(__file__).resolve().parent / "data"
"""Reference test vectors of the model (docs/model.md, "Reference test vectors")."""


@pytest.fixture(scope="session")
def data_dir() -> Path:
    return DATA


@pytest.fixture(scope="session")
def ti_cpu():
    """Taichi initialised once for the session: CPU, f64."""
    from taichi_sail.engines import runtime

    return runtime.init("cpu", "f64")


@pytest.fixture(scope="session")
def reference_randoms() -> np.ndarray:
    return np.load(DATA / "reference-randoms.npy")
