"""Adapter between the bridge and an autopilot that sails the boat to a target.

The engine's own autopilot (``ens.set_autopilot(enabled, target_x, target_y, arrival_radius)``,
the ensemble issue) is used when the engine has it: it steers and trims inside the kernel
and marks the boat ARRIVED within the radius. Until it lands, ``FallbackPilot`` does the same
job from Python between kernel launches: a heading controller on the rudder, a sheet
trimmed to the apparent wind, and tacking when the target lies in the no-go zone. Either
way the bridge sees one interface: ``engage``, ``disengage``, ``update``, ``arrived``.
"""

from __future__ import annotations

import math

import numpy as np

from taichi_sail.engines.api import ARRIVED, RUNNING

from .frames import sheeted_sail_angle, wind_from_hull, wrap_pi

CONTROL_PERIOD = 0.1
"""Seconds of simulated time between fallback-autopilot updates."""

ANGLE_OF_ATTACK = 0.54
"""Sail angle of attack the fallback pilot trims to, rad: the seed's lift function f1 peaks
at |Arg(v_WS)| about 2.6 rad, i.e. pi - 2.6 = 0.54 rad between the wind and the chord."""


class KernelPilot:
    """The engine's autopilot (``Ensemble.set_autopilot``) behind the bridge's interface."""

    name = "engine"

    def __init__(self, ens):
        self.ens = ens
        self.target = None

    def engage(self, x: float, y: float, radius: float, no_go: float) -> None:
        self._reset_status()
        self.target = (x, y)
        self.ens.set_autopilot(True, x, y, arrival_radius=radius)

    def disengage(self) -> None:
        if self.target is not None:
            self.ens.set_autopilot(False, 0.0, 0.0)
        self.target = None
        self._reset_status()

    def _reset_status(self):
        if int(self.ens.get("status")[0]) == ARRIVED:
            self.ens.set("status", np.array([RUNNING], dtype=np.int32))
            self.ens.set("stop_time", np.array([np.nan]))

    def update(self, snap: dict, wind: tuple[float, float]) -> None:
        pass

    def arrived(self, snap: dict) -> bool:
        return self.target is not None and int(snap["status"]) == ARRIVED


class FallbackPilot:
    """A small autopilot run from Python until the engine has its own.

    Rudder: PD on the heading error (positive gamma turns to starboard, alpha decreasing).
    Sail: sheeted to the apparent wind angle less ANGLE_OF_ATTACK, to leeward.
    Course: straight to the target unless it lies within ``no_go`` of the true wind; then
    close-hauled on the current tack, tacking when the target bearing is well over on the
    other side.
    """

    name = "fallback"
    KP, KD = 1.2, 1.5
    HEEL_MAX, HEEL_GAIN = 0.35, 1.5

    def __init__(self, ens):
        self.ens = ens
        self.target = None
        self.radius = 10.0
        self.no_go = math.radians(45.0)
        self.side = 0.0
        self.last_update = -1e9

    def engage(self, x: float, y: float, radius: float, no_go: float) -> None:
        if self.target != (x, y):
            self.side = 0.0
        self.target, self.radius, self.no_go = (x, y), radius, no_go
        self.last_update = -1e9

    def disengage(self) -> None:
        self.target = None

    def desired_heading(self, x, y, wind) -> float:
        tx, ty = self.target
        bearing = math.atan2(ty - y, tx - x)
        wind_from = math.atan2(-wind[1], -wind[0])
        off = wrap_pi(bearing - wind_from)  # target bearing relative to the wind's source
        margin = math.radians(5.0)
        if abs(off) >= self.no_go:
            self.side = 1.0 if off >= 0 else -1.0
            return bearing
        if self.side == 0.0 or (off * self.side < 0 and abs(off) > 0.5 * self.no_go):
            self.side = 1.0 if off >= 0 else -1.0
        return wrap_pi(wind_from + self.side * (self.no_go + margin))

    def update(self, snap: dict, wind: tuple[float, float]) -> None:
        if self.target is None or snap["t"] - self.last_update < CONTROL_PERIOD - 1e-9:
            return
        self.last_update = snap["t"]
        heading = self.desired_heading(snap["x"], snap["y"], wind)
        err = wrap_pi(heading - snap["alpha"])
        speed = math.hypot(snap["vx"], snap["vy"])
        if speed > 1.0:  # steer the course over ground: the keel lets the boat make leeway
            course = math.atan2(snap["vy"], snap["vx"])
            err = wrap_pi(heading - course)
        lim = self.ens.setup.limits
        gamma = float(np.clip(-self.KP * err + self.KD * snap["alpha_dot"], -lim.rudder_max, lim.rudder_max))
        theta = wind_from_hull(wind[0], wind[1], snap["vx"], snap["vy"], snap["alpha"])
        # ease the sheet as the boat heels past HEEL_MAX (as Rover's SAIL_HEEL_MAX does)
        ease = self.HEEL_GAIN * max(0.0, abs(snap["beta"]) - self.HEEL_MAX)
        sheet = float(np.clip(abs(theta) - ANGLE_OF_ATTACK + ease, 0.0, lim.sail_max))
        delta = sheeted_sail_angle(sheet, theta, snap["sail"])
        self.ens.command(rudder=gamma, sail=delta)

    def arrived(self, snap: dict) -> bool:
        if self.target is None:
            return False
        return math.hypot(snap["x"] - self.target[0], snap["y"] - self.target[1]) <= self.radius


def make_pilot(ens):
    """The engine's autopilot when it has one, else the fallback."""
    if hasattr(ens, "set_autopilot"):
        return KernelPilot(ens)
    return FallbackPilot(ens)
