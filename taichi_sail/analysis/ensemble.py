"""Wind-uncertainty ensembles: N boats, each in its own wind, sailed by the autopilot to a target.

``run_ensemble`` is what ``taichi-sail ensemble``, the design sweep and the browser app's
ensemble panel call. The autopilot's angles come from each design's cached polar.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Callable, Sequence

import numpy as np

from taichi_sail.control.settings import AutopilotSettings
from taichi_sail.engines.api import ARRIVED, DEFAULT_DT, RUNNING, STATUS_NAMES, EnsembleSetup
from taichi_sail.model.params import BoatParams, WindParams, check_real, check_target

QUANTILES = {"min": 0.0, "p5": 0.05, "p25": 0.25, "p50": 0.5, "p75": 0.75, "p95": 0.95, "max": 1.0}


@dataclass
class EnsembleResult:
    """Per-boat outcomes, arrays (N,), SI units; tracks of the first K boats at ``track_dt``."""

    status: np.ndarray
    arrival_time: np.ndarray
    distance_to_target: np.ndarray
    path_length: np.ndarray
    tacks: np.ndarray
    gybes: np.ndarray
    max_heel: np.ndarray
    tracks: dict = field(default_factory=dict)
    simulated_time: float = 0.0
    wall_seconds: float = 0.0
    boat_steps: int = 0

    @property
    def n_boats(self) -> int:
        return self.status.size

    @property
    def arrived(self) -> np.ndarray:
        return self.status == ARRIVED

    @property
    def failed(self) -> np.ndarray:
        return (self.status != ARRIVED) & (self.status != RUNNING)

    def arrival_stats(self, mask: np.ndarray | None = None) -> dict:
        """Quantiles and mean of the arrival time (s) of the arrived boats (None if none arrived)."""
        sel = self.arrived if mask is None else (self.arrived & mask)
        times = self.arrival_time[sel]
        if times.size == 0:
            return {k: None for k in list(QUANTILES) + ["mean"]}
        out = {k: float(np.quantile(times, q)) for k, q in QUANTILES.items()}
        out["mean"] = float(times.mean())
        return out

    def boat_rows(self):
        """Rows of boats.csv."""
        for i in range(self.n_boats):
            at = self.arrival_time[i]
            yield [i, STATUS_NAMES[int(self.status[i])], "" if not np.isfinite(at) else f"{at:.2f}",
                   f"{self.distance_to_target[i]:.3f}", f"{self.path_length[i]:.3f}", int(self.tacks[i]),
                   int(self.gybes[i]), f"{self.max_heel[i]:.5f}"]


BOATS_CSV_HEADER = ["boat", "status", "arrival_time", "distance_to_target", "path_length", "tacks", "gybes",
                    "max_heel"]


def run_ensemble(setup: EnsembleSetup, target: tuple[float, float], make_engine: Callable,
                 duration: float = 1800.0, arrival_radius: float = 10.0, n_tracks: int = 0,
                 track_dt: float = 1.0, settings: AutopilotSettings | None = None,
                 progress: Callable | None = None, angles=None) -> EnsembleResult:
    """Sail every boat of ``setup`` to ``target`` (world m) until all arrive or fail, or ``duration``.

    ``make_engine(setup, settings)`` builds the engine; ``angles`` is a PolarAngles, a list with
    one per ``setup.unique_designs``, or None (then each design's polar is computed or read from
    the cache).
    ``progress(t, arrived_fraction, boat_steps_per_s)`` is called about twice a second.
    """
    from taichi_sail.analysis.polar import autopilot_angles

    tx, ty = check_target(*target)
    duration = check_real("duration", duration, 0.0, 1e6)
    arrival_radius = check_real("arrival_radius", arrival_radius, 0.1, 1000.0)
    settings = settings or AutopilotSettings()
    n = setup.n_boats
    n_tracks = min(max(int(n_tracks), 0), n)
    if angles is None:
        angles = autopilot_angles(setup.unique_designs, lambda s: make_engine(s, settings), settings=settings,
                                  dt=setup.dt)
    ens = make_engine(setup, settings)
    ens.set_polar_angles(angles)
    ens.set_autopilot(True, tx, ty, arrival_radius)
    chunk = max(1, int(round(track_dt / setup.dt)))
    total_steps = int(round(duration / setup.dt))
    tracks = {k: [] for k in ("t", "x", "y", "alpha", "beta")}

    def record():
        if n_tracks:
            tracks["t"].append(ens.t)
            for k in ("x", "y", "alpha", "beta"):
                tracks[k].append(ens.get(k)[:n_tracks])

    record()
    start = time.perf_counter()
    last_report = start
    done = 0
    boat_steps = 0
    running = n
    while done < total_steps:
        k = min(chunk, total_steps - done)
        ens.advance(k)
        done += k
        boat_steps += running * k  # boats running at the chunk's start (an upper bound within a chunk)
        status = ens.get("status")
        running = int(np.count_nonzero(status == RUNNING))
        record()
        now = time.perf_counter()
        if progress is not None and (now - last_report > 0.5 or running == 0 or done >= total_steps):
            progress(ens.t, float(np.mean(status == ARRIVED)), boat_steps / max(now - start, 1e-9))
            last_report = now
        if running == 0:
            break
    if hasattr(ens, "sync"):
        ens.sync()
    wall = time.perf_counter() - start
    snap = ens.snapshot()
    arrival = np.where(snap["status"] == ARRIVED, snap["stop_time"], np.nan)
    return EnsembleResult(
        status=snap["status"], arrival_time=arrival,
        distance_to_target=np.hypot(tx - snap["x"], ty - snap["y"]),
        path_length=snap["path_length"], tacks=snap["tacks"], gybes=snap["gybes"], max_heel=snap["max_heel"],
        tracks={k: np.asarray(v) for k, v in tracks.items()} if n_tracks else {},
        simulated_time=ens.t, wall_seconds=wall, boat_steps=boat_steps)


def build_setup(n_boats: int, design: BoatParams | Sequence[BoatParams], wind: WindParams, seed: int,
                dt: float = DEFAULT_DT, realizations: int | None = None) -> EnsembleSetup:
    """Boats with their winds. For several designs, ``realizations`` winds per design: realization j
    of every design uses wind j (common random numbers), so designs are compared in the same winds."""
    from taichi_sail.model.wind import draw_randoms

    if isinstance(design, BoatParams):
        return EnsembleSetup.build(n_boats, design, wind, seed=seed, dt=dt)
    designs = list(design)
    r = draw_randoms(seed, realizations)
    boats = [d for d in designs for _ in range(realizations)]
    return EnsembleSetup.build(len(boats), boats, wind, randoms=np.tile(r, (len(designs), 1, 1, 1)), dt=dt)


__all__ = ["EnsembleResult", "run_ensemble", "build_setup", "BOATS_CSV_HEADER"]
