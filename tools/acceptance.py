"""Acceptance run of the autopilot: targets 300 m away in 8 directions, 256 boats each, wind 8/1/0.2
(``--wind`` for others).

Usage: .venv/bin/python tools/acceptance.py [--boats 256] [--duration 3600] [--seed 1]
       [--wind 8,1,0.2] [--setting NAME=VALUE ...]
Prints, per direction: share arrived by 1800 s and by the end, median arrival, tacks, VMG toward
the target, and the polar's best upwind VMG for comparison. ``--setting`` overrides an
AutopilotSettings field (SI units), e.g. ``--setting shoot_coast=0`` turns shooting off.

The directions are measured from the wind's long-run mean direction: the mean over all boats and
over the whole run. Not from the mean at t = 0: the wind model's phases phi_k = 2 pi r2 / r1 are
not uniform (small phases are more likely), so at t = 0 the boats' winds lean 4.5 deg (sigma 0.2
rad) to one side on average, and that lean is gone within about 60 s (docs/model.md).
"""

import argparse
import math
import time
from dataclasses import fields

import numpy as np

from taichi_sail.analysis.polar import autopilot_angles, compute_polar
from taichi_sail.control.settings import AutopilotSettings
from taichi_sail.engines import runtime
from taichi_sail.engines.api import EnsembleSetup
from taichi_sail.model.params import BoatParams, WindParams


def long_run_wind_direction(ensemble, duration: float) -> float:
    """The direction (rad, world frame) the wind comes from, averaged over every boat and over
    0..duration s in 10 s steps."""
    directions = []
    for t in np.arange(0.0, duration + 1.0, 10.0):
        w = ensemble.wind_at(float(t))
        directions.append(np.arctan2(-w[:, 1], -w[:, 0]))
    return float(np.unwrap(np.array(directions), axis=0).mean())


def settings_from_args(parser: argparse.ArgumentParser, items, fixed=()) -> AutopilotSettings:
    """AutopilotSettings with the ``NAME=VALUE`` overrides of ``--setting`` (SI units); a bad name
    (or one in ``fixed``, which the tool sets itself) or value ends the tool with parser.error."""
    known = sorted({f.name for f in fields(AutopilotSettings)} - set(fixed))
    overrides = {}
    for item in items:
        name, _, value = item.partition("=")
        if name not in known:
            parser.error(f"--setting: {name!r} is not an accepted autopilot setting; accepted: " + ", ".join(known))
        try:
            overrides[name] = float(value)
        except ValueError:
            parser.error(f"--setting {name}: {value!r} is not a number")
    try:
        return AutopilotSettings(**overrides)
    except ValueError as err:  # ParameterError: names the setting, the value and its range
        parser.error(f"--setting: {err}")


def wind_speeds_from_arg(parser: argparse.ArgumentParser, text: str, option: str = "--speeds") -> list[float]:
    """The comma-separated wind speeds of ``option``, m/s; a speed that is not a number in the seed's
    range [4, 12] ends the tool with parser.error."""
    speeds = []
    for item in text.split(","):
        try:
            speed = float(item)
        except ValueError:
            parser.error(f"{option}: {item!r} is not a number; expected comma-separated m/s in [4, 12]")
        if not 4.0 <= speed <= 12.0:
            parser.error(f"{option}: {speed:g} is outside the seed's range; expected m/s in [4, 12]")
        speeds.append(speed)
    return speeds


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--boats", type=int, default=256)
    ap.add_argument("--duration", type=float, default=3600.0)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--wind", default="8,1,0.2", metavar="MEAN,STD,DIR_STD",
                    help="wind mean m/s, speed std m/s, direction std rad (default 8,1,0.2)")
    ap.add_argument("--setting", action="append", default=[], metavar="NAME=VALUE")
    args = ap.parse_args()
    settings = settings_from_args(ap, args.setting)
    try:
        wind = WindParams(*(float(v) for v in args.wind.split(",")))
    except (TypeError, ValueError) as err:
        ap.error(f"--wind: {args.wind!r}: {err}; expected MEAN,STD,DIR_STD within the seed's ranges")
    runtime.init("cpu", "f64")
    from taichi_sail.engines.taichi_engine import TaichiEnsemble

    angles = autopilot_angles([BoatParams()], TaichiEnsemble)[0]
    polar = compute_polar([BoatParams()], TaichiEnsemble, wind_speeds=(wind.mean,))
    up_angle, up_vmg = polar.best_upwind()
    print(f"polar ({wind.mean:g} m/s): best upwind VMG {up_vmg[0]:.4f} m/s at {math.degrees(up_angle[0]):.0f} deg")
    n = 8 * args.boats
    setup = EnsembleSetup.build(n, wind=wind, seed=args.seed)
    e = TaichiEnsemble(setup, settings=settings)
    wind_from = long_run_wind_direction(e, args.duration)
    w = e.wind_at(0.0)
    at_start = float(np.arctan2(-w[:, 1], -w[:, 0]).mean())
    print(f"wind from {math.degrees(wind_from):.2f} deg (long-run mean; {math.degrees(at_start):.2f} deg at t = 0)")
    k = np.repeat(np.arange(8), args.boats)
    a = wind_from + k * np.pi / 4
    tx, ty = 300 * np.cos(a), 300 * np.sin(a)
    e.set_polar_angles(angles)
    e.set_autopilot(True, tx, ty)
    t0 = time.perf_counter()
    e.advance(int(1800 / setup.dt))
    s1800 = e.snapshot()
    e.advance(int((args.duration - 1800) / setup.dt))
    s = e.snapshot()
    wall = time.perf_counter() - t0
    print(f"{n} boats, {args.duration:.0f} s simulated in {wall:.0f} s wall")
    print("dir(deg from wind)  arrived@1800  arrived@end  capsized  p50(s)  tacks(med)  >=1 tack  gybes(med)  VMG m/s")
    for j in range(8):
        m = k == j
        arrived = s["status"][m] == 1
        d = np.hypot(tx[m] - s["x"][m], ty[m] - s["y"][m])
        elapsed = np.where(arrived, s["stop_time"][m], args.duration)
        vmg = ((300 - d) / elapsed).mean()
        p50 = np.median(s["stop_time"][m][arrived]) if arrived.any() else float("nan")
        print(f"{45 * j:>18}  {np.mean(s1800['status'][m] == 1):12.2f}  {arrived.mean():11.2f}  "
              f"{np.mean(s['status'][m] == 2):8.2f}  {p50:6.0f}  "
              f"{np.median(s['tacks'][m]):10.0f}  {np.mean(s['tacks'][m] >= 1):8.2f}  "
              f"{np.median(s['gybes'][m]):10.0f}  {vmg:7.3f}")


if __name__ == "__main__":
    main()
