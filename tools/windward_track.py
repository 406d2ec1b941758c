"""The track of one boat beating under the windward helm and under the PD helm on the steady beat.

A boat starts from rest toward a target 900 m dead upwind and sails for ``--duration`` s, once with
the autopilot's defaults (the windward helm below windward_max_wind) and once with
``windward_max_wind=0`` (the steady beat, always). ``--wind`` is a mean speed (steady wind) or
MEAN,STD,DIR_STD (gusty, seed 1). The picture shows both tracks with the wind blowing from the top of
the page, and prints the progress to windward.

Usage: .venv/bin/python tools/windward_track.py [--wind 8] [--duration 900]
       [--out docs/images/windward_helm.png]
"""

import argparse
import math

import numpy as np
from acceptance import wind_from_arg  # tools/ is on the path when a tool runs

from taichi_sail.analysis.polar import autopilot_angles
from taichi_sail.control.settings import AutopilotSettings
from taichi_sail.engines import runtime
from taichi_sail.engines.api import EnsembleSetup
from taichi_sail.model.params import BoatParams


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--wind", default="8,0,0", help="MEAN,STD,DIR_STD (m/s, m/s, rad) or a preset 4, 8, 12")
    ap.add_argument("--duration", type=float, default=900.0, help="seconds sailed, in [10, 3600]")
    ap.add_argument("--out", default="docs/images/windward_helm.png")
    args = ap.parse_args()
    wind = wind_from_arg(ap, args.wind)
    if not 10.0 <= args.duration <= 3600.0:
        ap.error(f"--duration: {args.duration:g} is not accepted; expected seconds in [10, 3600]")
    runtime.init("cpu", "f64")
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from taichi_sail.engines.taichi_engine import TaichiEnsemble

    angles = autopilot_angles([BoatParams()], TaichiEnsemble)[0]
    fig, ax = plt.subplots(figsize=(7, 5.5))
    runs = (("windward helm (default)", AutopilotSettings(), "tab:blue"),
            ("steady beat (windward_max_wind=0)", AutopilotSettings(windward_max_wind=0.0), "tab:red"))
    for label, settings, colour in runs:
        e = TaichiEnsemble(EnsembleSetup.build(1, wind=wind, seed=1), settings=settings)
        e.set_polar_angles(angles)
        w = e.wind_at(0)[0]
        wind_from = math.atan2(-w[1], -w[0])
        e.set_autopilot(True, 900.0 * math.cos(wind_from), 900.0 * math.sin(wind_from))
        xs, ys = [0.0], [0.0]
        for _ in range(int(args.duration)):
            e.advance(int(round(1.0 / e.dt)))
            xs.append(e.get("x")[0])
            ys.append(e.get("y")[0])
        x, y = np.asarray(xs), np.asarray(ys)
        # page frame: up = toward the wind, right = 90 deg clockwise of it
        up = x * math.cos(wind_from) + y * math.sin(wind_from)
        right = x * math.sin(wind_from) - y * math.cos(wind_from)
        ax.plot(right, up, color=colour, lw=1.2, label=f"{label}: {up[-1]:+.0f} m to windward")
        print(f"{label}: {up[-1]:+.1f} m to windward in {args.duration:.0f} s ({up[-1] / args.duration:+.3f} m/s)")
    ax.annotate("", xy=(0.93, 0.80), xytext=(0.93, 0.95), xycoords="axes fraction",
                arrowprops={"arrowstyle": "->", "lw": 2})
    ax.text(0.91, 0.87, "wind", transform=ax.transAxes, ha="right")
    ax.set_xlabel("across the wind, m")
    ax.set_ylabel("to windward, m")
    ax.set_title(f"Reference boat, wind {wind.mean:g} / {wind.std:g} / {wind.dir_std:g}, target 900 m dead upwind, "
                 f"{args.duration:.0f} s", fontsize=10)
    ax.legend(loc="lower left", fontsize=9)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(args.out, dpi=110)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
