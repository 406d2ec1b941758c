"""Shared fixtures: Taichi on the CPU in f64 (the suite never needs a GPU)."""

from pathlib import Path

import numpy as np
import pytest

SPEC = Path(__file__).resolve().parents[2] / "shared" / "spec"
if not SPEC.is_dir():  # CI: a copy of shared/ beside the clone
    SPEC = Path(__file__).resolve().parents[1].parent / "shared" / "spec"


@pytest.fixture(scope="session")
def spec_dir() -> Path:
    if not SPEC.is_dir():
        pytest.skip("../shared/spec is not present")
    return SPEC


@pytest.fixture(scope="session")
def ti_cpu():
    """Taichi initialised once for the session: CPU, f64."""
    from taichi_sail import runtime

    return runtime.init("cpu", "f64")


@pytest.fixture(scope="session")
def reference_randoms(spec_dir) -> np.ndarray:
    return np.load(spec_dir / "reference-randoms.npy")
