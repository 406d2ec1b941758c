"""Polar diagrams: boat speed against true wind angle, from heading-hold runs in steady wind.

Every (design, wind speed, true wind angle, sail angle) combination is one boat of a single
ensemble launch. Each boat starts at rest on its heading, holds it with the autopilot's
rudder law (MODE_HEADING) and a fixed sail, and is measured over the last ``measure`` seconds
of ``duration``: speed = |displacement| / measure (0 for a boat pushed backwards), and VMG = the
displacement along the wind (toward where it comes from) / measure. The polar keeps, per point,
the sail angle that gives the most speed; the best VMG angles keep the sail that gives the most
VMG. The sail goes to leeward: delta = -sign(twa) |delta|.

Two searches to windward follow the grid, per design and wind speed:

- the steady beat: the best upwind point of the grid refined on a finer grid around it
  (``BEAT_REFINEMENT``). Close to its best, the steady upwind VMG of this boat changes by about its own
  size per degree of heading, so the coarse grid alone misses it; the autopilot beats at this angle.
- the windward mode (``WINDWARD_GRID``): the heading held by a soft rudder, a gain on the heading
  error alone, with no feed-forward and no damping. The boat then does not settle: it bears away,
  gathers speed and luffs up again in a cycle of its own, and the cycle makes far more to windward
  than any steady state. These runs are longer, so that the window covers many cycles. The
  autopilot beats this way below ``windward_max_wind`` (its windward helm).

``taichi-sail polar`` runs every combination of the grids. The autopilot's own polar (``autopilot_polar``,
``AUTOPILOT_METHOD``) takes a sixth of the boat-steps: its runs take a longer RK4 step (``POLAR_DT``), those of
the steady beat and the windward mode are shorter; the sail angle is searched, not gridded (every fourth sail
angle first, then the neighbours of each best: ``sail_step``); the steady beat's centre is looked for from 30 deg
off the wind only, and its finer grid is searched along two lines; the windward mode's angle and sail are
searched the same way, and only at the wind speeds whose row the windward helm can read (``windward_speeds``).
docs/autopilot.md gives what each of these costs and changes.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Sequence

import numpy as np

from taichi_sail.control.settings import POLAR_WIND_SPEEDS, TABLE_TWA_STEP_DEG, AutopilotSettings, PolarAngles
from taichi_sail.engines.api import DEFAULT_DT, RUNNING, EnsembleSetup
from taichi_sail.model.angles import wrap
from taichi_sail.model.params import BoatParams, WindParams

TWA_DEG = tuple(range(0, 181, 5))
SAIL_DEG = tuple(range(0, 91, 5))

BEAT_REFINEMENT = {"twa_offsets_deg": tuple(range(-4, 5)), "sail_offsets_deg": tuple(np.arange(-5.0, 5.1, 1.25)),
                   "duration": 420.0, "measure": 300.0}
"""The steady beat's finer grid: 1 deg of heading and 1.25 deg of sail around the grid's best upwind point."""

WINDWARD_GRID = {"twa_deg": tuple(range(20, 51, 3)), "sail_deg": tuple(np.arange(35.0, 55.1, 2.5)),
                 "gains": (0.3, 0.45, 0.6), "duration": 900.0, "measure": 600.0}
"""The windward mode's search: commanded true wind angle deg, sail deg, rudder gain rad/rad; runs of
``duration`` s measured over the last ``measure`` s."""


@dataclass
class Polar:
    """Result for D designs, S wind speeds, A angles.

    speed : (D, S, A) best speed over sail angles, m/s
    best_sail : (D, S, A) sail angle |delta| giving it, rad
    vmg_up, vmg_down : (D, S, A) best VMG toward / away from the wind over sail angles, m/s
    status_ok : (D, S, A, K) runs that did not capsize
    beat : the steady beat per (D, S): ``angle`` rad, ``vmg`` m/s, ``sail`` |delta| rad, ``course`` rad (the
        course over ground made good, from the wind), ``refined_vmg`` (D, S, a, k) of the finer grid
    windward : the windward mode per (D, S) (``angle``, ``vmg``, ``sail``, ``course``, ``gain`` rad/rad), or
        None when not searched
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
    vmg_up_sail: np.ndarray
    """(D, S, A) |delta| of the best upwind VMG at each point, rad."""
    vmg_down_sail: np.ndarray
    """(D, S, A) |delta| of the best downwind VMG at each point, rad."""
    sail_table: np.ndarray
    """(D, S, A) |delta| of most speed among the sail angles whose heel at the end of the run is
    within the autopilot's heel limit (all sail angles if none is)."""
    vmg_up_course: np.ndarray
    """(D, S, A) angle, rad, between the wind and the course over ground of the best upwind-VMG
    run at each point (the heading's angle plus the leeway)."""
    beat: dict | None = None
    """Set by ``compute_polar`` once the steady beat is searched (always)."""
    windward: dict | None = None
    boat_steps: int = 0
    """Boat-steps the polar's runs took, all launches."""

    def best_upwind(self, d: int = 0):
        """Per wind speed: (angle rad, VMG m/s) of the best upwind VMG found: the largest of the grid, the steady
        beat and, where it was searched, the windward mode (its commanded angle)."""
        j = np.argmax(self.vmg_up[d], axis=1)
        angle, vmg = self.twa[j], self.vmg_up[d][np.arange(len(j)), j]
        for mode in (self.beat, self.windward):
            if mode is not None:
                better = mode["vmg"][d] > vmg
                angle, vmg = np.where(better, mode["angle"][d], angle), np.where(better, mode["vmg"][d], vmg)
        return angle, vmg

    def best_upwind_mode(self, d: int = 0) -> list[str]:
        """Per wind speed, which search found ``best_upwind``: 'grid', 'steady beat' or 'windward mode'."""
        names = []
        assert self.beat is not None, "compute_polar searches the steady beat"
        for s in range(len(self.wind_speeds)):
            found = {"grid": float(np.max(self.vmg_up[d, s])), "steady beat": float(self.beat["vmg"][d, s])}
            if self.windward is not None:
                found["windward mode"] = float(self.windward["vmg"][d, s])
            names.append(max(found, key=found.__getitem__))
        return names

    def best_downwind(self, d: int = 0):
        """Per wind speed: (angle rad, VMG m/s, positive downwind) of the best downwind VMG."""
        j = np.argmax(self.vmg_down[d], axis=1)
        return self.twa[j], self.vmg_down[d][np.arange(len(j)), j]

    def autopilot_angles(self, d: int = 0) -> PolarAngles:
        """The autopilot's polar data at POLAR_WIND_SPEEDS (interpolated over this polar's speeds): the steady
        beat, the best downwind VMG angle, the sail table and, where it was searched, the windward mode."""
        down, _ = self.best_downwind(d)
        twa_deg = np.degrees(self.twa)
        grid = np.arange(0, 181, TABLE_TWA_STEP_DEG)
        per_speed = np.stack([np.interp(grid, twa_deg[twa_deg >= 0], self.sail_table[d, s][twa_deg >= 0])
                              for s in range(len(self.wind_speeds))])
        sail = np.stack([np.interp(POLAR_WIND_SPEEDS, self.wind_speeds, per_speed[:, a]) for a in range(len(grid))],
                        axis=1)
        jd = np.argmax(self.vmg_down[d], axis=1)
        rows = np.arange(len(self.wind_speeds))
        run_sail = self.vmg_down_sail[d][rows, jd]

        def at_speeds(values):
            return tuple(np.interp(POLAR_WIND_SPEEDS, self.wind_speeds, values))

        windward = {}
        if self.windward is not None:
            # over the speeds where it was searched (the windward helm reads no other); held beyond them
            searched = np.isfinite(self.windward["angle"][d])

            def searched_at_speeds(values):
                return tuple(np.interp(POLAR_WIND_SPEEDS, self.wind_speeds[searched], values[searched]))

            windward = {"windward_angle": searched_at_speeds(np.abs(self.windward["angle"][d])),
                        "windward_sail": searched_at_speeds(self.windward["sail"][d]),
                        "windward_gain": searched_at_speeds(self.windward["gain"][d])}
        assert self.beat is not None, "compute_polar searches the steady beat"
        return PolarAngles(beat_angle=at_speeds(np.abs(self.beat["angle"][d])), run_angle=at_speeds(np.abs(down)),
                           beat_sail=at_speeds(self.beat["sail"][d]), run_sail=at_speeds(run_sail),
                           sail=tuple(map(tuple, sail)), beat_course=at_speeds(self.beat["course"][d]), **windward)


class _Work:
    """Boat-steps planned and done across the launches of one polar, for a progress report
    ``progress(done, total)``: the total grows as the searches plan further launches."""

    def __init__(self, progress: Callable | None):
        self.progress, self.done, self.total = progress, 0, 0

    def plan(self, boat_steps: int) -> None:
        self.total += int(boat_steps)
        self.report()

    def advance(self, boat_steps: int) -> None:
        self.done += int(boat_steps)
        self.report()

    def report(self) -> None:
        if self.progress is not None:
            self.progress(self.done, max(self.total, self.done))


LAUNCH_BOAT_STEPS = 500_000
"""Boat-steps per launch of a polar's heading-hold runs (fewer steps per launch the more runs), so that its
progress is reported about every half second of this machine's time."""


def _heading_hold(designs, make_engine, design_of_run, speed_of_run, twa, sail, gain, duration, measure, dt,
                  work: _Work | None = None):
    """One ensemble of heading-hold runs in steady wind, one run per entry of the (n,) arrays: design
    index, wind speed m/s, true wind angle rad, |sail| rad, rudder gain (0: the autopilot's rudder law).
    Returns per run: speed m/s (0 if pushed backwards), upwind VMG m/s (-inf if capsized), course made good
    from the wind rad, |heel| at the end rad, and whether it ran to the end.

    The runs advance in launches of about ``LAUNCH_BOAT_STEPS`` boat-steps, for the progress report: in
    steady wind a boat's arithmetic does not depend on how its run is split into launches."""
    n = len(design_of_run)
    work = work or _Work(None)
    winds = {v: WindParams(mean=float(v), std=0.0, dir_std=0.0) for v in np.unique(speed_of_run)}
    setup = EnsembleSetup.build(n, [designs[i] for i in design_of_run], [winds[v] for v in speed_of_run], seed=0,
                                dt=dt)
    ens = make_engine(setup)
    w = ens.wind_at(0.0)
    wind_from = np.arctan2(-w[:, 1], -w[:, 0])
    heading = wind_from + twa
    signed_sail = np.where(twa == 0.0, sail, -np.sign(twa) * sail)
    ens.set("alpha", heading)
    ens.set("sail", signed_sail)
    ens.command(sail=signed_sail)
    ens.set_heading_hold(heading)
    ens.set("heading_gain", gain)
    total = int(round(duration / dt))
    measure_from = total - int(round(measure / dt))
    work.plan(n * total)
    chunk = max(1, LAUNCH_BOAT_STEPS // n)
    x0, y0 = ens.get("x"), ens.get("y")
    done = 0
    for end in sorted({*range(chunk, total, chunk), measure_from, total} - {0}):
        ens.advance(end - done)
        work.advance(n * (end - done))
        done = end
        if end == measure_from:
            x0, y0 = ens.get("x"), ens.get("y")
    dx, dy = ens.get("x") - x0, ens.get("y") - y0
    ok = ens.get("status") == RUNNING
    forward = dx * np.cos(heading) + dy * np.sin(heading) > 0.0
    return {"speed": np.where(ok & forward, np.hypot(dx, dy) / measure, 0.0),
            "upwind": np.where(ok, (dx * np.cos(wind_from) + dy * np.sin(wind_from)) / measure, -np.inf),
            "course": np.abs(wrap(np.arctan2(dy, dx) - wind_from)), "heel": np.abs(ens.get("beta")), "ok": ok}


def _smoothed_argmax(values: np.ndarray, axis: int) -> np.ndarray:
    """argmax along ``axis`` of a 1-2-1 average over neighbours: one lucky run among unsteady ones (close to
    the wind this boat can oscillate) does not set the choice."""
    v = np.moveaxis(values, axis, -1)
    smooth = v.copy()
    finite = np.where(np.isfinite(v), v, np.nanmin(np.where(np.isfinite(v), v, np.nan)) - 1.0)
    smooth[..., 1:-1] = (finite[..., :-2] + 2 * finite[..., 1:-1] + finite[..., 2:]) / 4
    return np.argmax(smooth, axis=-1)


def compute_polar(designs: Sequence[BoatParams], make_engine, wind_speeds=POLAR_WIND_SPEEDS,
                  twa_deg=TWA_DEG, sail_deg=SAIL_DEG, duration: float = 420.0, measure: float = 300.0,
                  dt: float = DEFAULT_DT, settings: AutopilotSettings | None = None, signed: bool = False,
                  windward: dict | None = None, sail_step: int = 1,
                  beat: dict | None = None, beat_centre: dict | None = None,
                  windward_speeds: Sequence[float] | None = None, progress: Callable | None = None) -> Polar:
    """Run the heading-hold grid, then the steady beat's refinement (one launch) and, with ``windward`` (e.g.
    ``WINDWARD_GRID``), the windward mode's search (one launch).

    ``make_engine(setup)`` builds the engine. ``signed=True`` also runs negative angles
    (the other tack), returned as twa in [-180, 180] (for the symmetry check).

    The cheaper forms (``AUTOPILOT_METHOD``): ``sail_step`` > 1 runs every ``sail_step``-th sail angle of
    ``sail_deg`` first, then, launch after launch, the untried neighbours of each point's best sail angles
    (most speed within the heel limit, best VMG up and down) until every best has both neighbours tried: on a
    curve with one maximum that finds the grid's best, without the other sail angles (their entries of the
    per-sail arrays are NaN; ``vmg_up`` abaft the beam and ``vmg_down`` forward of it are over the sail angles
    tried). ``beat`` replaces ``BEAT_REFINEMENT``. ``beat_centre`` ({"from_deg"}) looks for the steady beat's
    centre only from that angle off the wind to the beam (else at every heading of the grid): an oscillating run
    closer to the wind can come out ahead by luck (docs/autopilot.md). ``windward_speeds`` (a subset of
    ``wind_speeds``) are the speeds where the windward mode is searched; its entries at the others are NaN.
    ``progress(done, total)`` gets the boat-steps done and planned as the launches run.
    """
    designs = list(designs)
    work = _Work(progress)
    twa = np.radians(np.asarray(twa_deg, dtype=np.float64))
    if signed:
        twa = np.concatenate([-twa[::-1][:-1], twa]) if twa[0] == 0 else np.concatenate([-twa[::-1], twa])
    sails = np.radians(np.asarray(sail_deg, dtype=np.float64))
    speeds = np.asarray(wind_speeds, dtype=np.float64)
    D, S, A, K = len(designs), len(speeds), len(twa), len(sails)
    limit = (settings or AutopilotSettings()).heel_limit
    d_i, s_i, a_i = (g.ravel() for g in np.meshgrid(np.arange(D), np.arange(S), np.arange(A), indexing="ij"))
    runs = _sail_search(designs, make_engine, d_i, speeds[s_i], twa[a_i], np.zeros(d_i.size), sails, sail_step,
                        _grid_scores(twa[a_i], limit), duration, measure, dt, work)
    runs = {k: v.reshape(D, S, A, K) for k, v in runs.items()}
    tried = runs["tried"]
    speed = np.where(tried, runs["speed"], -np.inf)
    upwind = runs["upwind"]  # -inf where capsized or not tried
    course = runs["course"]
    kbest = np.argmax(speed, axis=3)
    heel_ok = tried & (runs["heel"] <= limit)
    capped = np.where(heel_ok, speed, np.where(tried, -1.0, -np.inf))
    kcapped = np.where(heel_ok.any(axis=3), np.argmax(capped, axis=3), kbest)
    kup = np.argmax(upwind, axis=3)
    vmg_up = upwind.max(axis=3)
    downwind = np.where(np.isfinite(upwind), -upwind, -np.inf)
    polar = Polar(sail_table=sails[kcapped], vmg_up_sail=sails[kup],
                  vmg_up_course=np.take_along_axis(course, kup[..., None], 3)[..., 0],
                  vmg_down_sail=sails[np.argmax(downwind, axis=3)],
                  designs=designs, wind_speeds=speeds, twa=twa, sails=sails,
                  speed=np.take_along_axis(speed, kbest[..., None], 3)[..., 0],
                  best_sail=sails[kbest], vmg_up=vmg_up, vmg_down=downwind.max(axis=3),
                  status_ok=runs["ok"] & tried)
    positive = twa >= 0.0
    upwind_for_centre = vmg_up
    if beat_centre is not None:
        upwind_for_centre = np.where(_centre_headings(twa, beat_centre["from_deg"]), vmg_up, -np.inf)
    j = np.flatnonzero(positive)[_smoothed_argmax(upwind_for_centre[:, :, positive], axis=2)]
    centre_twa = np.abs(twa[j])
    centre_sail = np.take_along_axis(polar.vmg_up_sail, j[..., None], 2)[..., 0]
    polar.beat = _steady_beat(designs, make_engine, speeds, centre_twa, centre_sail, dt, beat or BEAT_REFINEMENT,
                              work)
    if windward is not None:
        searched = np.isin(speeds, np.asarray(speeds if windward_speeds is None else windward_speeds, float))
        if searched.any():
            polar.windward = _windward_mode(designs, make_engine, speeds, searched, windward, dt, work)
    polar.boat_steps = work.done
    return polar


def _sail_search(designs, make_engine, design_of, speed_of, twa_of, gain_of, sails, sail_step, scores, duration,
                 measure, dt, work) -> dict:
    """Heading-hold runs of P points (design index, wind speed m/s, true wind angle rad, rudder gain: (P,)
    arrays) at every sail angle of ``sails`` (K,), or, with ``sail_step`` > 1, searched: every
    ``sail_step``-th sail angle (and the last) first, then, launch after launch, the untried neighbours of each
    point's best sail angle by each of ``scores(runs)`` ((P, K) arrays, -inf where a run does not count) until
    every best has both neighbours tried. Returns (P, K) arrays: ``tried`` (bool) and the ``_heading_hold``
    results where tried (speed, course and heel NaN, upwind -inf and ok False elsewhere)."""
    P, K = len(design_of), len(sails)
    out = {"tried": np.zeros((P, K), dtype=bool), "speed": np.full((P, K), np.nan),
           "upwind": np.full((P, K), -np.inf), "course": np.full((P, K), np.nan), "heel": np.full((P, K), np.nan),
           "ok": np.zeros((P, K), dtype=bool)}
    todo = np.zeros((P, K), dtype=bool)
    todo[:, ::max(1, int(sail_step))] = True
    todo[:, -1] = True
    while todo.any():
        p_i, k_i = np.nonzero(todo)
        runs = _heading_hold(designs, make_engine, design_of[p_i], speed_of[p_i], twa_of[p_i], sails[k_i],
                             gain_of[p_i], duration, measure, dt, work)
        out["tried"][p_i, k_i] = True
        for key in ("speed", "upwind", "course", "heel", "ok"):
            out[key][p_i, k_i] = runs[key]
        todo = np.zeros((P, K), dtype=bool)
        for score in scores(out):
            best = np.argmax(score, axis=1)
            counts = np.isfinite(score[np.arange(P), best])
            for k in (best - 1, best + 1):
                inside = counts & (k >= 0) & (k < K)
                todo[np.flatnonzero(inside), k[inside]] = True
        todo &= ~out["tried"]
    return out


def _centre_headings(twa: np.ndarray, from_deg: float) -> np.ndarray:
    """(A,) where the steady beat's centre may lie: from ``from_deg`` off the wind to the beam."""
    return (np.abs(twa) >= np.radians(from_deg) - 1e-9) & (np.abs(twa) <= np.pi / 2)


def _grid_scores(twa_of: np.ndarray, limit: float):
    """What the grid's sail search looks for at each point: most speed among the sail angles within the heel
    limit (all, if none is; the sail table), the best VMG to windward at headings forward of the beam and
    the best VMG downwind abaft it (the steady beat and the best run angle lie there)."""
    forward = (np.abs(twa_of) <= np.pi / 2)[:, None]
    abaft = (np.abs(twa_of) >= np.pi / 2)[:, None]

    def scores(runs):
        tried, upwind = runs["tried"], runs["upwind"]
        speed = np.where(tried, runs["speed"], -np.inf)
        heel_ok = tried & (runs["heel"] <= limit)
        capped = np.where(heel_ok.any(axis=1, keepdims=True), np.where(heel_ok, speed, -np.inf), speed)
        return (capped, np.where(forward, upwind, -np.inf),
                np.where(abaft & np.isfinite(upwind), -upwind, -np.inf))

    return scores


def _steady_beat(designs, make_engine, speeds, centre_twa, centre_sail, dt, r=BEAT_REFINEMENT, work=None) -> dict:
    """The finer grid ``r`` (``BEAT_REFINEMENT``) around each (design, speed)'s best upwind point of the grid.

    With ``r["line_search"]`` two lines of it instead of every combination: its headings at the grid's sail,
    then its sails at the heading found (``refined_vmg`` then holds only those runs, NaN elsewhere)."""
    da = np.radians(np.asarray(r["twa_offsets_deg"], dtype=float))
    dk = np.radians(np.asarray(r["sail_offsets_deg"], dtype=float))
    D, S, A, K = len(designs), len(speeds), len(da), len(dk)

    def launch(a_of, k_of):
        """Runs at offsets a_of, k_of (D, S, n) index arrays; their (D, S, n) results."""
        n = a_of.shape[2]
        d_i, s_i, _ = (g.ravel() for g in np.meshgrid(np.arange(D), np.arange(S), np.arange(n), indexing="ij"))
        twa = np.clip(centre_twa[d_i, s_i] + da[a_of.ravel()], 0.0, np.pi)
        sail = np.clip(centre_sail[d_i, s_i] + dk[k_of.ravel()], 0.0, np.pi / 2)
        runs = _heading_hold(designs, make_engine, d_i, speeds[s_i], twa, sail, np.zeros(d_i.size), r["duration"],
                             r["measure"], dt, work)
        return {k: v.reshape(D, S, n) for k, v in (("twa", twa), ("sail", sail), ("upwind", runs["upwind"]),
                                                    ("course", runs["course"]))}

    if not r.get("line_search"):
        a_of, k_of = (np.broadcast_to(g.ravel(), (D, S, A * K)) for g in np.meshgrid(np.arange(A), np.arange(K),
                                                                                      indexing="ij"))
        runs = launch(a_of, k_of)
        upwind = runs["upwind"].reshape(D, S, A, K)
        kbest = np.argmax(upwind, axis=3)
        per_angle = np.take_along_axis(upwind, kbest[..., None], 3)[..., 0]
        a = _smoothed_argmax(per_angle, axis=2)
        pick = (a * K + np.take_along_axis(kbest, a[..., None], 2)[..., 0])[..., None]
    else:
        centre_k = int(np.argmin(np.abs(dk)))
        line = launch(np.broadcast_to(np.arange(A), (D, S, A)), np.full((D, S, A), centre_k))
        a = _smoothed_argmax(line["upwind"], axis=2)
        runs = launch(np.broadcast_to(a[..., None], (D, S, K)), np.broadcast_to(np.arange(K), (D, S, K)))
        pick = np.argmax(runs["upwind"], axis=2)[..., None]
        upwind = np.full((D, S, A, K), np.nan)
        upwind[..., centre_k] = line["upwind"]
        upwind[np.arange(D)[:, None, None], np.arange(S)[None, :, None], a[..., None], np.arange(K)] = runs["upwind"]
    take = {k: np.take_along_axis(v, pick, 2)[..., 0] for k, v in runs.items()}
    return {"angle": take["twa"], "sail": take["sail"], "vmg": take["upwind"], "course": take["course"],
            "refined_vmg": upwind}


def _windward_mode(designs, make_engine, speeds, searched, grid: dict, dt, work=None) -> dict:
    """The windward mode's search per design and speed where ``searched`` (S,) is set: every (commanded angle,
    gain) of ``grid`` at every sail angle; or, with ``grid["sail_step"]``, the sail angle searched at each
    (``_sail_search``), and with ``grid["angle_step"]`` the angle too: every ``angle_step``-th angle (and the
    last) first, then the untried neighbours of the best one until both of its neighbours are tried. The (D, S)
    results are NaN at the other speeds."""
    twa = np.radians(np.asarray(grid["twa_deg"], dtype=float))
    sails = np.radians(np.asarray(grid["sail_deg"], dtype=float))
    gains = np.asarray(grid["gains"], dtype=float)
    D, S = len(designs), len(speeds)
    A, G, K = len(twa), len(gains), len(sails)
    rows = np.flatnonzero(searched)
    R = rows.size
    upwind = np.full((D, R, A, G, K), -np.inf)
    course = np.full((D, R, A, G, K), np.nan)
    todo = np.zeros((D, R, A), dtype=bool)
    todo[:, :, ::max(1, int(grid.get("angle_step", 1)))] = True
    todo[:, :, -1] = True
    tried = np.zeros_like(todo)
    while todo.any():
        d_i, r_i, a_i = (np.repeat(v, G) for v in np.nonzero(todo))
        g_i = np.tile(np.arange(G), d_i.size // G)
        runs = _sail_search(designs, make_engine, d_i, speeds[rows][r_i], twa[a_i], gains[g_i], sails,
                            grid.get("sail_step", 1), lambda r: (r["upwind"],), grid["duration"], grid["measure"],
                            dt, work)
        upwind[d_i, r_i, a_i, g_i] = runs["upwind"]
        course[d_i, r_i, a_i, g_i] = runs["course"]
        tried |= todo
        best = np.argmax(upwind.max(axis=(3, 4)), axis=2)
        todo = np.zeros_like(todo)
        for a in (best - 1, best + 1):
            d_n, r_n = np.nonzero((a >= 0) & (a < A))
            todo[d_n, r_n, a[d_n, r_n]] = True
        todo &= ~tried
    # per (design, row): the best of its runs, first in (angle, sail, gain) order
    flat = upwind.transpose(0, 1, 2, 4, 3).reshape(D, R, -1)
    a, k, g = np.unravel_index(np.argmax(flat, axis=2), (A, K, G))
    at = (np.arange(D)[:, None], np.arange(R)[None, :], a, g, k)
    out = {}
    for key, values in (("angle", twa[a]), ("sail", sails[k]), ("gain", gains[g]), ("vmg", upwind[at]),
                        ("course", course[at])):
        out[key] = np.full((D, S), np.nan)
        out[key][:, rows] = values
    return out


# --- the autopilot's cache: one polar per boat design --------------------------------------

def _cache_dir() -> Path:
    base = os.environ.get("TAICHI_SAIL_CACHE") or os.path.join(
        os.environ.get("XDG_CACHE_HOME", os.path.expanduser("~/.cache")), "taichi-sail")
    return Path(base) / "polar"


CALIBRATION_SETTINGS = ("k_p", "k_d", "heel_limit", "windward_max_wind")
"""The autopilot settings a design's cached polar data depends on: the heading-hold runs use the
rudder law, the sail table the heel limit, and the windward mode is searched below windward_max_wind."""


def computing_backend(backend: Sequence[str] | None = None) -> tuple[str, str]:
    """(arch, precision) of the engine that computes a polar: ``backend`` where given, else the Taichi runtime
    this process runs (cpu f64 if none yet). Part of the cache key: an angle table is the argmax of speeds that
    differ in their last bits between backends and precisions, so a table computed on one never silently steers
    a boat on another."""
    if backend is not None:
        arch, precision = backend
        return str(arch), str(precision)
    from taichi_sail.engines import runtime

    now = runtime.current()
    return (now["arch"], now["precision"]) if now else ("cpu", "f64")


def _cache_key(design: BoatParams, settings: AutopilotSettings, dt: float,
               backend: Sequence[str] | None = None) -> str:
    payload = json.dumps({"boat": design.as_dict(), "dt": _run_dt(dt), "backend": list(computing_backend(backend)),
                          "settings": {name: getattr(settings, name) for name in CALIBRATION_SETTINGS},
                          "grid": [POLAR_WIND_SPEEDS, TWA_DEG, SAIL_DEG],
                          "method": AUTOPILOT_METHOD,
                          "version": 12}, sort_keys=True)
    return hashlib.sha256(payload.encode()).hexdigest()[:24]


_memory: dict[str, PolarAngles] = {}


def _angles_to_json(angles: PolarAngles) -> dict:
    """Every PolarAngles field as (nested) lists, for the disk cache."""
    return {f.name: np.asarray(getattr(angles, f.name), dtype=float).tolist() for f in dataclasses.fields(angles)}


def _angles_from_json(data: dict) -> PolarAngles:
    """The inverse of ``_angles_to_json`` (the fields back as nested tuples); KeyError if one is missing."""
    def as_tuple(value):
        return tuple(as_tuple(v) for v in value) if isinstance(value, list) else value

    return PolarAngles(**{f.name: as_tuple(data[f.name]) for f in dataclasses.fields(PolarAngles)})

POLAR_DT = 0.05
"""s: the RK4 step of the autopilot polar's runs (or the ensemble's dt, if longer): 2.5 times fewer steps than
at 0.02 s, for steady speeds that differ by under 1e-4 of themselves on a reach for the reference boat and the
12 m hull (docs/autopilot.md)."""

AUTOPILOT_METHOD: dict[str, dict[str, Any]] = {
    "grid": {"sail_step": 4, "duration": 240.0, "measure": 120.0},
    "beat_centre": {"from_deg": 30.0},
    "beat": dict(BEAT_REFINEMENT, duration=240.0, measure=120.0, line_search=True),
    "windward": dict(WINDWARD_GRID, gains=(0.45,), duration=600.0, measure=400.0, sail_step=2, angle_step=2),
}
"""The autopilot's own polar (``autopilot_polar``): the grid with every fourth sail angle first and then the
neighbours of the best ones (``compute_polar``'s ``sail_step``), 240 s runs measured over the last 120 s; the
steady beat's centre the grid's best upwind heading from 30 deg to the beam, its finer grid
searched along two lines (its headings, then its sails), 240 s runs; the windward mode at the one rudder gain,
0.45, that ``taichi-sail polar`` finds best at every speed for the reference boat, every other angle and sail
angle first, then the neighbours of the best, 600 s runs measured over the last 400 s. ``taichi-sail polar``
runs every combination for 420 s (900 s for the windward mode); docs/autopilot.md measures what each choice
costs and changes."""


def _run_dt(dt: float) -> float:
    return max(float(dt), POLAR_DT)


def windward_speeds(settings: AutopilotSettings) -> tuple[float, ...]:
    """The POLAR_WIND_SPEEDS whose windward-mode row the windward helm can read: it steers by the mean wind
    only below ``windward_max_wind`` and interpolates linearly between the speeds, so a row is read only if the
    speed below it is under windward_max_wind (the first row always, unless the helm is off: 0)."""
    v = POLAR_WIND_SPEEDS
    if settings.windward_max_wind <= 0.0:
        return ()
    return tuple(s for i, s in enumerate(v) if i == 0 or v[i - 1] < settings.windward_max_wind)


def autopilot_polar(designs: Sequence[BoatParams], make_engine, settings: AutopilotSettings | None = None,
                    dt: float = DEFAULT_DT, progress: Callable | None = None) -> Polar:
    """The autopilot's polar of ``designs`` by ``AUTOPILOT_METHOD``, all designs' runs in the same launches,
    at the RK4 step ``POLAR_DT`` (or ``dt``, if longer). ``progress(done, total)``: boat-steps."""
    settings = settings or AutopilotSettings()
    m = AUTOPILOT_METHOD
    return compute_polar(designs, make_engine, dt=_run_dt(dt), settings=settings, windward=m["windward"],
                         beat=m["beat"], beat_centre=m["beat_centre"], windward_speeds=windward_speeds(settings),
                         progress=progress, **m["grid"])


def cached_angles(designs: Sequence[BoatParams], settings: AutopilotSettings | None = None, dt: float = DEFAULT_DT,
                  use_disk: bool = True, backend: Sequence[str] | None = None) -> list[PolarAngles | None]:
    """Each design's autopilot angles if they are cached (in memory, or on disk unless ``use_disk`` is False),
    else None: nothing is computed. ``backend``: (arch, precision), see ``computing_backend``."""
    settings = settings or AutopilotSettings()
    out = []
    for d in designs:
        k = _cache_key(d, settings, dt, backend)
        path = _cache_dir() / f"{k}.json"
        if k not in _memory and use_disk and path.is_file():
            try:
                _memory[k] = _angles_from_json(json.loads(path.read_text()))
            except (OSError, ValueError, KeyError, TypeError):
                pass
        out.append(_memory.get(k))
    return out


def autopilot_angles(designs: Sequence[BoatParams], make_engine, settings: AutopilotSettings | None = None,
                     dt: float = DEFAULT_DT, use_disk: bool = True, compute=None,
                     backend: Sequence[str] | None = None) -> list[PolarAngles]:
    """The autopilot's angles for each design, computed once per design and cached
    (in memory and under ``$TAICHI_SAIL_CACHE`` or ``~/.cache/taichi-sail/polar``).
    Designs not cached are computed together (``autopilot_polar``: every design's runs in the same launches),
    or by ``compute(designs) -> [PolarAngles]`` where given (on a cluster: one design per task, the same
    numbers, since every boat of a launch is independent); only this process writes the cache.
    Computing says so on stderr (``taichi_sail.progress``): what, why, where it is cached, a progress bar.
    ``backend``: the (arch, precision) that ``make_engine`` or ``compute`` runs (``computing_backend``); the
    cache holds one table per design and backend."""
    from taichi_sail import progress

    settings = settings or AutopilotSettings()
    keys = [_cache_key(d, settings, dt, backend) for d in designs]
    found = cached_angles(designs, settings, dt, use_disk, backend)
    missing = []
    for d, a in zip(designs, found):
        if a is None and d not in missing:
            missing.append(d)
    if missing:
        what = f"{len(missing)} design{'s' if len(missing) > 1 else ''}"
        why = "once per design: the autopilot's angles"
        where = f"cached in {_cache_dir()}" if use_disk else "not cached on disk"
        if compute is not None:
            with progress.phase(f"computing the autopilot's polar of {what} on the cluster, one task each", why,
                                where):
                computed = list(compute(missing))
        else:
            with progress.phase(f"computing the autopilot's polar of {what}", why, where) as phase:
                polar = autopilot_polar(missing, make_engine, settings=settings, dt=dt, progress=phase.update)
            computed = [polar.autopilot_angles(i) for i in range(len(missing))]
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


__all__ = ["Polar", "compute_polar", "autopilot_polar", "autopilot_angles", "cached_angles",
           "windward_speeds", "computing_backend", "AUTOPILOT_METHOD", "POLAR_DT", "TWA_DEG", "SAIL_DEG"]
