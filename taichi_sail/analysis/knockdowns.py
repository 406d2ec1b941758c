"""Knockdowns no control could prevent: the best depowering there is, from the spec's start.

At the spec's start every boat lies at rest with its sail at pi/4; in a strong gust some are knocked down
before the sail, slewing at its limited rate, can be let go. Which ones is a property of the boat and its
wind alone, and this run decides it: whatever a control does, it cannot take the force off the sail sooner.
"""

from __future__ import annotations

import math

import numpy as np

from taichi_sail.engines.api import CAPSIZED, EnsembleSetup
from taichi_sail.model.physics import rotate


def start_knockdowns(setup: EnsembleSetup, make_engine, seconds: float = 5.0) -> np.ndarray:
    """(N,) bool: the boats of ``setup`` that capsize within ``seconds`` of the spec's start even with the best
    depowering there is. From t = 0, at every step, the sail is commanded to lie along the apparent wind at
    the hull (where this model's sail has neither lift nor drag), to the one of the two alignments nearer its
    present angle, so that it gets there as fast as its slew rate allows; the rudder stays centred.
    ``make_engine(setup)`` builds the engine."""
    e = make_engine(setup)
    sail_max = setup.limits.sail_max
    for _ in range(int(round(seconds / setup.dt))):
        w = e.wind_at()
        aw_x, aw_y = rotate(w[:, 0] - e.get("vx"), w[:, 1] - e.get("vy"), -e.get("alpha"))
        sail = e.get("sail")
        nearest = sail + np.mod(np.arctan2(aw_y, aw_x) - sail + math.pi / 2, math.pi) - math.pi / 2
        e.command(sail=np.clip(nearest, -sail_max, sail_max))
        e.advance(1)
    return e.get("status") == CAPSIZED


__all__ = ["start_knockdowns"]
