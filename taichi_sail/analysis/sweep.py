"""Design sweeps: the grid of designs an ensemble is run over."""

from __future__ import annotations

from typing import Sequence

import numpy as np

from taichi_sail.model.params import BoatParams


def sweep_designs(base: BoatParams, sweeps: Sequence[tuple[str, np.ndarray]]) -> list[BoatParams]:
    """The grid of designs: every combination of the swept parameters' values (validated)."""
    grids = np.meshgrid(*[values for _, values in sweeps], indexing="ij")
    names = [name for name, _ in sweeps]
    points = np.stack([g.ravel() for g in grids], axis=1)
    return [base.replace(**{nm: float(v) for nm, v in zip(names, row)}) for row in points]
