"""Polar diagrams: boat speed against true wind angle, from heading-hold runs in steady wind.

Every (design, wind speed, true wind angle, sail angle) combination is one boat of a single
ensemble launch. Each boat starts at rest on its heading, holds it with the autopilot's
rudder law (MODE_HEADING) and a fixed sail, and is measured over the last
``measure`` seconds of ``duration``: speed = |displacement| / measure (0 for a boat pushed
backwards), and VMG = the displacement along the wind (toward where it comes from) / measure. The polar keeps, per
point, the sail angle that gives the most speed; the best VMG angles keep the sail that
gives the most VMG. The sail goes to leeward: delta = -sign(twa) |delta|.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Sequence

import numpy as np

from taichi_sail.control.settings import POLAR_WIND_SPEEDS, TABLE_TWA_STEP_DEG, AutopilotSettings, PolarAngles, wrap
from taichi_sail.engines.api import DEFAULT_DT, RUNNING, EnsembleSetup
from taichi_sail.model.params import BoatParams, WindParams

TWA_DEG = tuple(range(0, 181, 5))
SAIL_DEG = tuple(range(0, 91, 5))


@dataclass
class Polar:
    """Result for D designs, S wind speeds, A angles.

    speed : (D, S, A) best speed over sail angles, m/s
    best_sail : (D, S, A) sail angle |delta| giving it, rad
    vmg : (D, S, A) best VMG toward the wind over sail angles, m/s (negative: downwind)
    vmg_sail : (D, S, A) |delta| giving the best upwind VMG at each point, rad
    """

    designs: list
    wind_speeds: np.ndarray
    twa: np.ndarray
    sails: np.ndarray
    speed: np.ndarray
    best_sail: np.ndarray
    vmg_up: np.ndarray
    vmg_down: np.ndarray
    status_ok: np.ndarray
    vmg_up_sail: np.ndarray = None
    """(D, S, A) |delta| of the best upwind VMG at each point, rad."""
    vmg_down_sail: np.ndarray = None
    """(D, S, A) |delta| of the best downwind VMG at each point, rad."""
    sail_table: np.ndarray = None
    """(D, S, A) |delta| of most speed among the sail angles whose heel at the end of the run is
    within the autopilot's heel limit (all sail angles if none is)."""
    vmg_up_course: np.ndarray = None
    """(D, S, A) angle, rad, between the wind and the course over ground of the best upwind-VMG
    run at each point (the heading's angle plus the leeway)."""

    def best_upwind(self, d: int = 0):
        """Per wind speed: (angle rad, VMG m/s) of the best upwind VMG: the largest measured over
        every angle and sail angle of the grid."""
        j = np.argmax(self.vmg_up[d], axis=1)
        return self.twa[j], self.vmg_up[d][np.arange(len(j)), j]

    def beat_index(self, d: int = 0) -> np.ndarray:
        """Per wind speed, the index of the autopilot's beat angle: the best upwind VMG smoothed
        over neighbouring angles (a 1-2-1 average), so that one lucky run among unsteady ones
        (close to the wind this boat oscillates) does not set it."""
        v = self.vmg_up[d]
        smooth = v.copy()
        smooth[:, 1:-1] = (v[:, :-2] + 2 * v[:, 1:-1] + v[:, 2:]) / 4
        return np.argmax(smooth, axis=1)

    def best_downwind(self, d: int = 0):
        """Per wind speed: (angle rad, VMG m/s, positive downwind) of the best downwind VMG."""
        j = np.argmax(self.vmg_down[d], axis=1)
        return self.twa[j], self.vmg_down[d][np.arange(len(j)), j]

    def autopilot_angles(self, d: int = 0) -> PolarAngles:
        """Beat and run angles at POLAR_WIND_SPEEDS (interpolated over this polar's speeds)."""
        ju = self.beat_index(d)
        up = self.twa[ju]
        down, _ = self.best_downwind(d)
        twa_deg = np.degrees(self.twa)
        grid = np.arange(0, 181, TABLE_TWA_STEP_DEG)
        per_speed = np.stack([np.interp(grid, twa_deg[twa_deg >= 0], self.sail_table[d, s][twa_deg >= 0])
                              for s in range(len(self.wind_speeds))])
        sail = np.stack([np.interp(POLAR_WIND_SPEEDS, self.wind_speeds, per_speed[:, a]) for a in range(len(grid))],
                        axis=1)
        jd = np.argmax(self.vmg_down[d], axis=1)
        rows = np.arange(len(self.wind_speeds))
        beat_sail = self.vmg_up_sail[d][rows, ju]
        run_sail = self.vmg_down_sail[d][rows, jd]
        beat_course = self.vmg_up_course[d][rows, ju]
        return PolarAngles(beat_angle=tuple(np.abs(np.interp(POLAR_WIND_SPEEDS, self.wind_speeds, up))),
                           run_angle=tuple(np.abs(np.interp(POLAR_WIND_SPEEDS, self.wind_speeds, down))),
                           beat_sail=tuple(np.interp(POLAR_WIND_SPEEDS, self.wind_speeds, beat_sail)),
                           run_sail=tuple(np.interp(POLAR_WIND_SPEEDS, self.wind_speeds, run_sail)),
                           sail=tuple(map(tuple, sail)),
                           beat_course=tuple(np.interp(POLAR_WIND_SPEEDS, self.wind_speeds, beat_course)))


def compute_polar(designs: Sequence[BoatParams], make_engine, wind_speeds=POLAR_WIND_SPEEDS,
                  twa_deg=TWA_DEG, sail_deg=SAIL_DEG, duration: float = 420.0, measure: float = 300.0,
                  dt: float = DEFAULT_DT, settings: AutopilotSettings | None = None, signed: bool = False) -> Polar:
    """Run the heading-hold grid in one ensemble launch.

    ``make_engine(setup)`` builds the engine. ``signed=True`` also runs negative angles
    (the other tack), returned as twa in [-180, 180] (for the symmetry check).
    """
    designs = list(designs)
    twa = np.radians(np.asarray(twa_deg, dtype=np.float64))
    if signed:
        twa = np.concatenate([-twa[::-1][:-1], twa]) if twa[0] == 0 else np.concatenate([-twa[::-1], twa])
    sails = np.radians(np.asarray(sail_deg, dtype=np.float64))
    speeds = np.asarray(wind_speeds, dtype=np.float64)
    D, S, A, K = len(designs), len(speeds), len(twa), len(sails)
    grid = np.meshgrid(np.arange(D), np.arange(S), np.arange(A), np.arange(K), indexing="ij")
    d_i, s_i, a_i, k_i = (g.ravel() for g in grid)
    n = d_i.size
    boats = [designs[i] for i in d_i]
    winds_by_speed = [WindParams(mean=float(v), std=0.0, dir_std=0.0) for v in speeds]
    winds = [winds_by_speed[i] for i in s_i]
    setup = EnsembleSetup.build(n, boats, winds, seed=0, dt=dt)
    ens = make_engine(setup)
    w = ens.wind_at(0.0)
    wind_from = np.arctan2(-w[:, 1], -w[:, 0])
    heading = wind_from + twa[a_i]
    sail = -np.sign(twa[a_i]) * sails[k_i]
    sail = np.where(twa[a_i] == 0.0, sails[k_i], sail)
    ens.set("alpha", heading)
    ens.set("sail", sail)
    ens.command(sail=sail)
    ens.set_heading_hold(heading)
    settle_steps = int(round((duration - measure) / dt))
    measure_steps = int(round(measure / dt))
    ens.advance(settle_steps)
    x0, y0 = ens.get("x"), ens.get("y")
    ens.advance(measure_steps)
    dx, dy = ens.get("x") - x0, ens.get("y") - y0
    ok = ens.get("status") == RUNNING
    forward = dx * np.cos(heading) + dy * np.sin(heading) > 0.0
    speed = np.where(forward, np.hypot(dx, dy) / measure, 0.0)
    upwind = (dx * np.cos(wind_from) + dy * np.sin(wind_from)) / measure
    course = np.abs(wrap(np.arctan2(dy, dx) - wind_from)).reshape(D, S, A, K)
    speed = np.where(ok, speed, 0.0).reshape(D, S, A, K)
    upwind = np.where(ok, upwind, -np.inf).reshape(D, S, A, K)
    kbest = np.argmax(speed, axis=3)
    limit = (settings or AutopilotSettings()).heel_limit
    heel_ok = (np.abs(ens.get("beta")) <= limit).reshape(D, S, A, K)
    capped = np.where(heel_ok, speed, -1.0)
    kcapped = np.where(heel_ok.any(axis=3), np.argmax(capped, axis=3), kbest)
    kup = np.argmax(upwind, axis=3)
    return Polar(sail_table=sails[kcapped], vmg_up_sail=sails[kup],
                 vmg_up_course=np.take_along_axis(course, kup[..., None], 3)[..., 0],
                 vmg_down_sail=sails[np.argmax(np.where(np.isfinite(upwind), -upwind, -np.inf), axis=3)],
                 designs=designs, wind_speeds=speeds, twa=twa, sails=sails,
                 speed=np.take_along_axis(speed, kbest[..., None], 3)[..., 0],
                 best_sail=sails[kbest],
                 vmg_up=upwind.max(axis=3),
                 vmg_down=np.where(np.isfinite(upwind), -upwind, -np.inf).max(axis=3),
                 status_ok=ok.reshape(D, S, A, K))


# --- the autopilot's cache: one polar per boat design --------------------------------------

def _cache_dir() -> Path:
    base = os.environ.get("TAICHI_SAIL_CACHE") or os.path.join(
        os.environ.get("XDG_CACHE_HOME", os.path.expanduser("~/.cache")), "taichi-sail")
    return Path(base) / "polar"


CALIBRATION_SETTINGS = ("k_p", "k_d", "heel_limit", "heel_ease", "wind_time_constant", "mean_wind_time_constant",
                        "foot_angle", "foot_time", "pinch_angle_light", "pinch_angle_strong", "pinch_time_light",
                        "pinch_time_strong", "pinch_wind_light", "pinch_wind_strong", "pinch_heel_limit")
"""The autopilot settings a design's cached polar data depends on: the heading-hold runs use the
rudder law and the heel limit, the pinch-and-foot calibration sails the beat with these."""


def _cache_key(design: BoatParams, settings: AutopilotSettings, dt: float) -> str:
    payload = json.dumps({"boat": design.as_dict(), "dt": dt,
                          "settings": {name: getattr(settings, name) for name in CALIBRATION_SETTINGS},
                          "grid": [POLAR_WIND_SPEEDS, TWA_DEG, AUTOPILOT_POLAR_GRID, CYCLE_CALIBRATION],
                          "version": 9}, sort_keys=True)
    return hashlib.sha256(payload.encode()).hexdigest()[:24]


CYCLE_CALIBRATION = {"distance": 900.0, "settle": 100.0, "measure": 500.0, "min_gain": 0.005}
"""The pinch-and-foot calibration: a target ``distance`` m dead upwind in steady wind, the gain to
windward measured over ``measure`` s after ``settle`` s; the cycle is used where it makes at
least ``min_gain`` m/s more than the plain beat."""


def calibrate_pinch_cycle(designs: Sequence[BoatParams], angles: Sequence[PolarAngles], make_engine,
                          settings: AutopilotSettings | None = None, dt: float = DEFAULT_DT) -> list[tuple]:
    """Per design, the ``PolarAngles.pinch_cycle`` flags at ``POLAR_WIND_SPEEDS``.

    Every (design, wind speed) sails a beat from rest toward a target dead upwind in steady wind,
    its wind estimate settled (so that the cycle runs from the start), twice: with the cycle and
    without (two ensemble launches). The cycle parameters are the same for every design, tuned on
    the reference boat; on other designs it can lose (docs/autopilot.md), so it is kept only where
    it gains. A capsize counts as no gain.
    """
    designs, angles = list(designs), list(angles)
    # one leg (no tacks); the gust threshold out of the way: the flags alone switch the cycle here
    settings = dataclasses.replace(settings or AutopilotSettings(), beat_corridor=1e5, pinch_max_gust=10.0)
    speeds = np.asarray(POLAR_WIND_SPEEDS)
    n_speeds = len(speeds)
    boats = [d for d in designs for _ in speeds]
    winds = [WindParams(mean=float(v), std=0.0, dir_std=0.0) for _ in designs for v in speeds]
    setup = EnsembleSetup.build(len(boats), boats, winds, seed=0, dt=dt)
    c = CYCLE_CALIBRATION
    gained = {}
    for use in (1.0, 0.0):
        ens = make_engine(setup)
        ens.set_autopilot_settings(settings)
        ens.set_polar_angles([dataclasses.replace(a, pinch_cycle=(use,) * n_speeds) for a in angles])
        w = ens.wind_at(0.0)
        wind_from = np.arctan2(-w[:, 1], -w[:, 0])
        beat = np.concatenate([np.asarray(a.beat_angle, float) for a in angles])
        ens.set("alpha", wind_from + beat)
        ens.set_autopilot(True, c["distance"] * np.cos(wind_from), c["distance"] * np.sin(wind_from))
        for name, values in (("wind_est_x", w[:, 0]), ("wind_est_y", w[:, 1]), ("wind_mean_x", w[:, 0]),
                             ("wind_mean_y", w[:, 1]), ("wind_gust", np.zeros(len(boats)))):
            ens.set(name, values)
        ens.advance(int(round(c["settle"] / dt)))
        up0 = ens.get("x") * np.cos(wind_from) + ens.get("y") * np.sin(wind_from)
        ens.advance(int(round(c["measure"] / dt)))
        up = ens.get("x") * np.cos(wind_from) + ens.get("y") * np.sin(wind_from)
        gained[use] = np.where(ens.get("status") == RUNNING, (up - up0) / c["measure"], -np.inf)
    use_cycle = (gained[1.0] >= gained[0.0] + c["min_gain"]).reshape(len(designs), n_speeds)
    return [tuple(float(u) for u in row) for row in use_cycle]


_memory: dict[str, PolarAngles] = {}


def _angles_to_json(angles: PolarAngles) -> dict:
    """Every PolarAngles field as (nested) lists, for the disk cache."""
    return {f.name: np.asarray(getattr(angles, f.name), dtype=float).tolist() for f in dataclasses.fields(angles)}


def _angles_from_json(data: dict) -> PolarAngles:
    """The inverse of ``_angles_to_json`` (the fields back as nested tuples); KeyError if one is missing."""
    def as_tuple(value):
        return tuple(as_tuple(v) for v in value) if isinstance(value, list) else value

    return PolarAngles(**{f.name: as_tuple(data[f.name]) for f in dataclasses.fields(PolarAngles)})

AUTOPILOT_POLAR_GRID = {"sail_deg": SAIL_DEG, "duration": 240.0, "measure": 120.0}
"""The autopilot's own polar has shorter runs than ``taichi-sail polar`` so that a new design
costs seconds, not minutes; the sail angles stay 5 deg apart (the best beat trim is a narrow
optimum) and the runs long enough that the oscillating runs close to the wind do not win
by luck (shorter windows did, docs/autopilot.md)."""


def autopilot_angles(designs: Sequence[BoatParams], make_engine, settings: AutopilotSettings | None = None,
                     dt: float = DEFAULT_DT, use_disk: bool = True, compute=None) -> list[PolarAngles]:
    """The autopilot's angles for each design, computed once per design and cached
    (in memory and under ``$TAICHI_SAIL_CACHE`` or ``~/.cache/taichi-sail/polar``).
    Designs not cached are computed together in one ensemble launch, or by
    ``compute(designs) -> [PolarAngles]`` where given (on a cluster: one design per task, the same
    numbers, since every boat of the launch is independent); only this process writes the cache."""
    settings = settings or AutopilotSettings()
    keys = [_cache_key(d, settings, dt) for d in designs]
    missing = []
    for d, k in zip(designs, keys):
        if k in _memory:
            continue
        path = _cache_dir() / f"{k}.json"
        if use_disk and path.is_file():
            try:
                _memory[k] = _angles_from_json(json.loads(path.read_text()))
                continue
            except (OSError, ValueError, KeyError, TypeError):
                pass
        if d not in missing:
            missing.append(d)
    if missing and compute is not None:
        computed = list(compute(missing))
    elif missing:
        polar = compute_polar(missing, make_engine, dt=dt, settings=settings, **AUTOPILOT_POLAR_GRID)
        angles = [polar.autopilot_angles(i) for i in range(len(missing))]
        cycles = calibrate_pinch_cycle(missing, angles, make_engine, settings=settings, dt=dt)
        computed = [dataclasses.replace(a, pinch_cycle=cycle) for a, cycle in zip(angles, cycles)]
    if missing:
        key_of = dict(zip(designs, keys))
        for d, a in zip(missing, computed):
            k = key_of[d]
            _memory[k] = a
            if use_disk:
                try:
                    _cache_dir().mkdir(parents=True, exist_ok=True)
                    tmp = _cache_dir() / f".{k}.{os.getpid()}.tmp"
                    tmp.write_text(json.dumps({**_angles_to_json(_memory[k]), "boat": d.as_dict()}))
                    os.replace(tmp, _cache_dir() / f"{k}.json")
                except OSError:
                    pass  # a read-only home only costs recomputation
    return [_memory[k] for k in keys]


__all__ = ["Polar", "compute_polar", "autopilot_angles", "calibrate_pinch_cycle", "TWA_DEG", "SAIL_DEG"]
