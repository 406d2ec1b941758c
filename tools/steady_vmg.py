"""Steady wind: the autopilot's VMG toward a target 900 m dead upwind and one dead
downwind at 4, 8 and 12 m/s (or ``--speeds``; sigma 0), to compare with the polar's best VMGs.

Two figures per run: the closing speed, (distance at the start - distance at the end) / time, and
the speed made good along the wind (the polar's VMG): the boat's progress up or down the wind
divided by the time. On a beat to a target 900 m upwind the boat is often 1,000 m across the wind
at the end, which the closing speed counts against it and the polar's VMG does not.

Usage: .venv/bin/python tools/steady_vmg.py [--distance 900] [--duration 1800]
       [--speeds 4,6,8,10,12] [--setting NAME=VALUE ...]
"""

import argparse
import math

import numpy as np
from acceptance import settings_from_args, wind_speeds_from_arg  # tools/ is on the path

from taichi_sail.analysis.polar import autopilot_angles
from taichi_sail.engines import runtime
from taichi_sail.engines.api import ARRIVED, EnsembleSetup
from taichi_sail.model.params import BoatParams, WindParams


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--distance", type=float, default=900.0)
    ap.add_argument("--duration", type=float, default=1800.0)
    ap.add_argument("--speeds", default="4,8,12", help="true wind speeds, m/s, comma-separated (default 4,8,12)")
    ap.add_argument("--setting", action="append", default=[], metavar="NAME=VALUE")
    args = ap.parse_args()
    settings = settings_from_args(ap, args.setting)
    speeds = wind_speeds_from_arg(ap, args.speeds)
    runtime.init("cpu", "f64")
    from taichi_sail.engines.taichi_engine import TaichiEnsemble

    angles = autopilot_angles([BoatParams()], TaichiEnsemble)[0]
    dist = args.distance
    print("wind m/s  upwind: closing  along wind (tacks)   downwind: closing  along wind (gybes)")
    for speed in speeds:
        e = TaichiEnsemble(EnsembleSetup.build(2, wind=WindParams(speed, 0, 0)), settings=settings)
        e.set_polar_angles(angles)
        w = e.wind_at(0)[0]
        wind_from = math.atan2(-w[1], -w[0])
        c, s = math.cos(wind_from), math.sin(wind_from)
        e.set_autopilot(True, [dist * c, -dist * c], [dist * s, -dist * s])
        e.advance(int(round(args.duration / e.dt)))
        snap = e.snapshot()
        d = np.hypot(snap["target_x"] - snap["x"], snap["target_y"] - snap["y"])
        elapsed = np.where(snap["status"] == ARRIVED, snap["stop_time"], args.duration)
        closing = (dist - d) / elapsed
        along = np.array([snap["x"][0] * c + snap["y"][0] * s, -(snap["x"][1] * c + snap["y"][1] * s)]) / elapsed
        print(f"{speed:8.0f}  {closing[0]:15.3f}  {along[0]:10.3f} ({snap['tacks'][0]})"
              f"  {closing[1]:17.3f}  {along[1]:10.3f} ({snap['gybes'][1]})")


if __name__ == "__main__":
    main()
