"""The autopilot's polar by its method (``polar.AUTOPILOT_METHOD``) against the previous one, per design: how far
each of the autopilot's angles moved, and the boat-steps each took.

Usage: .venv/bin/python tools/polar_methods.py [--lengths 5:12:8] [--reference-cache DIR] [--spread SECONDS]
       [--json FILE] [--markdown FILE]

The previous method is ``taichi_sail.runners.bench_polar.REFERENCE`` (the full grid at 0.02 s, 240 s runs, the
windward mode at every speed), computed here, or read from ``--reference-cache``, the polar cache
(``$TAICHI_SAIL_CACHE``) that the previous version of taichi-sail filled for the same designs. The designs are
the reference boat with the hull lengths of ``--lengths`` (START:STOP:COUNT, the README's sweep by default).
The windward mode's angles are compared at the speeds whose row the windward helm reads (``windward_speeds``);
the sail table apart from 70 deg on (where this boat holds a steady course) and below it (where it oscillates
and sails only while turning).

``--spread S`` also computes the previous method with every run S seconds longer, measured over a window of the
same length ending S seconds later, and gives how far its angles moved from the previous method's own: how well
the previous method's angles are defined at all (a boat that has settled makes the same speed in both windows).
"""

import argparse
import glob
import json
import os

import numpy as np

from taichi_sail import progress
from taichi_sail.analysis import polar as P
from taichi_sail.control.settings import POLAR_WIND_SPEEDS, AutopilotSettings
from taichi_sail.engines import runtime
from taichi_sail.model.params import BoatParams
from taichi_sail.runners.bench_polar import REFERENCE

PER_SPEED = ("beat_angle", "beat_sail", "beat_course", "run_angle", "run_sail", "windward_angle", "windward_sail")
STEADY_FROM_DEG = 70


def reference_from_cache(folder: str, designs) -> list:
    found = {}
    for path in glob.glob(os.path.join(folder, "polar", "*.json")):
        with open(path) as fh:
            data = json.load(fh)
        found[BoatParams(**data["boat"])] = P._angles_from_json(data)
    missing = [d.length for d in designs if d not in found]
    if missing:
        raise SystemExit(f"--reference-cache {folder}: no polar for the lengths {missing}")
    return [found[d] for d in designs]


def differences(new, old, read_rows) -> dict:
    out = {}
    for name in PER_SPEED:
        d = np.degrees(np.abs(np.asarray(getattr(new, name)) - np.asarray(getattr(old, name))))
        out[name] = float(d[read_rows].max() if name.startswith("windward") else d.max())
    sail = np.degrees(np.abs(np.asarray(new.sail) - np.asarray(old.sail)))
    steady = np.arange(sail.shape[1]) * 5 >= STEADY_FROM_DEG
    out["sail_table_steady_max"] = float(sail[:, steady].max())
    out["sail_table_steady_moved"] = int((sail[:, steady] > 1e-9).sum())
    out["sail_table_steady_entries"] = int(sail[:, steady].size)
    out["sail_table_rest_max"] = float(sail[:, ~steady].max())
    out["sail_table_rest_moved"] = int((sail[:, ~steady] > 1e-9).sum())
    out["sail_table_rest_entries"] = int(sail[:, ~steady].size)
    return out


def markdown(rows: list[dict]) -> str:
    spread = any("what" in r for r in rows)
    head = (["compared to the previous method"] if spread else []) + [
        "length m", "beat", "beat sail", "course", "run", "run sail", "windward", "windward sail",
        "sail table from 70 deg: max, moved", "below 70 deg: max, moved", "boat-steps, M: method / previous"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in rows:
        d = r["max_change_deg"]
        cells = ([r["what"]] if spread else []) + [f"{r['length']:g}"] + [f"{d[n]:.1f}" for n in PER_SPEED]
        cells.append(f"{d['sail_table_steady_max']:.0f}, {d['sail_table_steady_moved']} of "
                     f"{d['sail_table_steady_entries']}")
        cells.append(f"{d['sail_table_rest_max']:.0f}, {d['sail_table_rest_moved']} of {d['sail_table_rest_entries']}")
        ref = "-" if r.get("reference_boat_steps") is None else f"{r['reference_boat_steps'] / 1e6:.1f}"
        cells.append(f"{r['boat_steps'] / 1e6:.2f} / {ref}")
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--lengths", default="5:12:8", help="hull lengths START:STOP:COUNT, m (default 5:12:8)")
    ap.add_argument("--reference-cache", metavar="DIR", help="the previous version's polar cache for these designs")
    ap.add_argument("--spread", type=float, metavar="SECONDS",
                    help="also the previous method with its runs and their window SECONDS longer, against itself")
    ap.add_argument("--json", help="write the comparison here")
    ap.add_argument("--markdown", help="write the table here")
    args = ap.parse_args(argv)
    if args.spread is not None and not args.spread > 0:
        ap.error(f"--spread: {args.spread:g}; expected a positive number of seconds")
    try:
        a, b, c = args.lengths.split(":")
        lengths = np.linspace(float(a), float(b), int(c))
        designs = [BoatParams(length=float(v)) for v in lengths]
    except ValueError as err:
        ap.error(f"--lengths: {args.lengths!r}: {err}; expected START:STOP:COUNT within [5, 12] m")
    runtime.init("cpu", "f64")
    from taichi_sail.engines.taichi_engine import TaichiEnsemble

    def make(setup, settings=None):
        return TaichiEnsemble(setup, settings)

    with progress.phase(f"the autopilot's polar of {len(designs)} designs by its method") as ph:
        new = P.autopilot_polar(designs, make, progress=ph.update)
    reference_steps = None
    def previous_method(later: float = 0.0):
        r = REFERENCE
        what = "by the previous method" + (f", its runs {later:g} s longer" if later else "")
        with progress.phase(f"the autopilot's polar of {len(designs)} designs {what}") as ph:
            ref = P.compute_polar(designs, make, dt=r["dt"], duration=r["duration"] + later, measure=r["measure"],
                                  windward=dict(P.WINDWARD_GRID, gains=r["windward_gains"], duration=
                                                P.WINDWARD_GRID["duration"] + later),
                                  beat=dict(P.BEAT_REFINEMENT, duration=P.BEAT_REFINEMENT["duration"] + later),
                                  progress=ph.update)
        return [ref.autopilot_angles(i) for i in range(len(designs))], ref.boat_steps / len(designs)

    if args.reference_cache:
        old = reference_from_cache(args.reference_cache, designs)
    else:
        old, reference_steps = previous_method()
    read_rows = np.isin(POLAR_WIND_SPEEDS, P.windward_speeds(AutopilotSettings()))
    rows = [{"length": d.length, "max_change_deg": differences(new.autopilot_angles(i), old[i], read_rows),
             "boat_steps": new.boat_steps / len(designs), "reference_boat_steps": reference_steps}
            for i, d in enumerate(designs)]
    if args.spread:
        later, later_steps = previous_method(args.spread)
        for r in rows:
            r["what"] = "this method"
        rows += [{"what": f"itself, runs {args.spread:g} s longer", "length": d.length,
                  "max_change_deg": differences(later[i], old[i], read_rows), "boat_steps": later_steps,
                  "reference_boat_steps": reference_steps} for i, d in enumerate(designs)]
    text = markdown(rows)
    print(text)
    print(f"\nboat-steps per design: {new.boat_steps / len(designs) / 1e6:.2f} M by the method"
          + ("" if reference_steps is None else f", {reference_steps / 1e6:.1f} M by the previous one"))
    if args.json:
        with open(args.json, "w") as fh:
            reference = "the previous version's polar cache" if args.reference_cache else REFERENCE
            json.dump({"lengths": lengths.tolist(), "reference": reference, "rows": rows, "spread_s": args.spread,
                       "method": P.AUTOPILOT_METHOD, "polar_dt": P.POLAR_DT}, fh, indent=2)
    if args.markdown:
        with open(args.markdown, "w") as fh:
            fh.write(text + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
