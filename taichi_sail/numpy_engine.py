"""The NumPy engine: the oracle and the performance baseline, vectorized over boats.

It integrates ``physics.derivative`` (the NumPy twin of the dynamics) with RK4 and
follows the step of ``engine``'s module docstring.
"""

from __future__ import annotations

import math

import numpy as np

from .engine import CAPSIZED, NONFINITE, RUNNING, Ensemble, EnsembleSetup, start_state
from .physics import BoatArrays, derivative
from .wind import wind_velocity


class NumpyEnsemble(Ensemble):
    """N boats in NumPy (float64 only)."""

    engine_name = "numpy"

    def __init__(self, setup: EnsembleSetup, printed_rudder_sign: bool = False):
        super().__init__(setup)
        self.boat = BoatArrays.from_table(setup.boats)
        init = start_state(self.n_boats)
        self._y = np.stack([init[n] for n in ("x", "y", "vx", "vy", "alpha", "alpha_dot", "beta", "beta_dot")], axis=1)
        self._q = {"rudder": init["rudder"], "sail": init["sail"],
                   "rudder_cmd": init["rudder"].copy(), "sail_cmd": init["sail"].copy()}
        self._status = np.zeros(self.n_boats, dtype=np.int32)
        self._stop_time = np.full(self.n_boats, np.nan)
        self.printed_rudder_sign = printed_rudder_sign
        self.precision = "f64"
        self.controller = None
        """Optional callable(ensemble, running_mask) run before each step (the autopilot hook)."""

    _STATE_INDEX = {n: i for i, n in enumerate(("x", "y", "vx", "vy", "alpha", "alpha_dot", "beta", "beta_dot"))}

    def get(self, name: str) -> np.ndarray:
        if name in self._STATE_INDEX:
            return self._y[:, self._STATE_INDEX[name]].copy()
        if name == "status":
            return self._status.copy()
        if name == "stop_time":
            return self._stop_time.copy()
        return self._q[name].copy()

    def set(self, name: str, values) -> None:
        values = np.broadcast_to(np.asarray(values, dtype=np.float64), (self.n_boats,))
        if name in self._STATE_INDEX:
            self._y[:, self._STATE_INDEX[name]] = values
        elif name == "status":
            self._status[:] = values
        elif name == "stop_time":
            self._stop_time[:] = values
        else:
            self._q[name][:] = values

    def _wind(self, t):
        s = self.setup
        w = wind_velocity(t, s.omega, s.phase, s.wind[:, 0], s.wind[:, 1], s.wind[:, 2])
        return w[:, 0], w[:, 1]

    def _slew(self, running):
        lim = self.setup.limits
        for name, rate, bound in (("rudder", lim.rudder_rate, lim.rudder_max), ("sail", lim.sail_rate, lim.sail_max)):
            actual, cmd = self._q[name], self._q[name + "_cmd"]
            step = np.clip(cmd - actual, -rate * self.dt, rate * self.dt)
            actual[:] = np.where(running, np.clip(actual + step, -bound, bound), actual)

    def _advance(self, n_steps: int) -> None:
        dt = self.dt
        f = derivative
        for i in range(n_steps):
            running = self._status == RUNNING
            if not running.any():
                break
            t = (self.steps_done + i) * dt
            if self.controller is not None:
                self.controller(self, t, running)
            self._slew(running)
            rudder, sail, boat, y = self._q["rudder"], self._q["sail"], self.boat, self._y
            w0, wh, w1 = self._wind(t), self._wind(t + dt / 2.0), self._wind(t + dt)
            k1 = f(y, rudder, sail, *w0, boat, self.printed_rudder_sign)
            k2 = f(y + dt / 2.0 * k1, rudder, sail, *wh, boat, self.printed_rudder_sign)
            k3 = f(y + dt / 2.0 * k2, rudder, sail, *wh, boat, self.printed_rudder_sign)
            k4 = f(y + dt * k3, rudder, sail, *w1, boat, self.printed_rudder_sign)
            with np.errstate(all="ignore"):
                new = y + dt / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
            finite = np.isfinite(new).all(axis=1)
            bad = running & ~finite
            ok = running & finite
            self._y[ok] = new[ok]
            capsized = ok & (np.abs(self._y[:, 6]) >= math.pi / 2.0)
            self._status[bad] = NONFINITE
            self._status[capsized] = CAPSIZED
            self._stop_time[bad | capsized] = t + dt
