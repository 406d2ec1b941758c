"""Steady wind: where the dead-upwind VMG goes, at 4, 8 and 12 m/s (or ``--speeds``; sigma 0).

For a target 1,000 m dead upwind, two runs per wind speed over 1,500 s after the first 100 s:
one with ``beat_corridor`` 300 m (the boat tacks often) and one with no corridor (no tacks).
Prints the height lost by the start from rest (the first 100 s), the legs' own VMG along the
wind, and the height each tack costs: (legs-only gain - gain with tacks) / extra tacks.

Usage: .venv/bin/python tools/upwind_costs.py [--speeds 4,8,12] [--setting NAME=VALUE ...]
"""

import argparse
import dataclasses
import math

from acceptance import settings_from_args, wind_speeds_from_arg  # tools/ is on the path when a tool runs

from taichi_sail.analysis.polar import autopilot_angles
from taichi_sail.engines import runtime
from taichi_sail.engines.api import EnsembleSetup
from taichi_sail.model.params import BoatParams, WindParams

START, MEASURE, DISTANCE = 100.0, 1500.0, 1000.0


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--setting", action="append", default=[], metavar="NAME=VALUE")
    ap.add_argument("--speeds", default="4,8,12", help="true wind speeds, m/s, comma-separated (default 4,8,12)")
    args = ap.parse_args()
    speeds = wind_speeds_from_arg(ap, args.speeds)
    base = settings_from_args(ap, args.setting, fixed=("beat_corridor",))
    runtime.init("cpu", "f64")
    from taichi_sail.engines.taichi_engine import TaichiEnsemble

    angles = autopilot_angles([BoatParams()], TaichiEnsemble)[0]
    print("wind m/s  start m  legs VMG m/s  with tacks VMG m/s (tacks)  m per tack  max heel deg")
    for speed in speeds:
        runs = []
        for corridor in (300.0, 1e5):
            e = TaichiEnsemble(EnsembleSetup.build(1, wind=WindParams(speed, 0, 0)),
                               settings=dataclasses.replace(base, beat_corridor=corridor))
            e.set_polar_angles(angles)
            w = e.wind_at(0)[0]
            wind_from = math.atan2(-w[1], -w[0])
            c, s = math.cos(wind_from), math.sin(wind_from)
            e.set_autopilot(True, [DISTANCE * c], [DISTANCE * s])
            e.advance(int(round(START / e.dt)))
            q = e.snapshot()
            up0, tacks0 = q["x"][0] * c + q["y"][0] * s, q["tacks"][0]
            e.advance(int(round(MEASURE / e.dt)))
            q = e.snapshot()
            runs.append((q["x"][0] * c + q["y"][0] * s - up0, q["tacks"][0] - tacks0, up0, q["max_heel"][0]))
        (gain_t, n_t, start, heel), (gain_l, n_l, _, _) = runs
        per_tack = (gain_l - gain_t) / max(n_t - n_l, 1)
        print(f"{speed:8.0f}  {start:7.1f}  {gain_l / MEASURE:12.4f}  {gain_t / MEASURE:18.4f} ({n_t:3d})"
              f"  {per_tack:10.1f}  {math.degrees(heel):12.0f}")


if __name__ == "__main__":
    main()
