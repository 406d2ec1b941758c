"""Acceptance run of the autopilot: targets 300 m away in 8 directions from the wind, 256 boats each,
for each wind and seed asked for.

Usage: .venv/bin/python tools/acceptance.py [--wind 8] [--wind 12 ...] [--seeds 1,2,3] [--boats 256]
       [--duration 3600] [--directions 0,45,...] [--setting NAME=VALUE ...] [--json FILE] [--markdown FILE]

``--wind`` takes a preset, 4, 8 or 12 (``WIND_PRESETS``: the mean with the speed and direction spread
that go with it), or MEAN,STD,DIR_STD (m/s, m/s, rad); it may be repeated (default: 8). ``--setting``
overrides an AutopilotSettings field (SI units), e.g. ``--setting header_tack=3.1416`` turns header tacks off;
the autopilot's polar is computed with the same settings (``heel_limit`` shapes its sail table).

Prints, per wind and direction (all seeds together; the spread over seeds in brackets where more than one
is run): the share arrived by 1,800 s and by the end, capsized, knocked down at the start, still sailing at
the end, the share of the boats the start left standing that arrived by 1,800 s, the median arrival time,
the median number of tacks, and the mean VMG toward the target. A boat "knocked down at the start" capsizes
even in the run with the best depowering there is from t = 0
(``taichi_sail.analysis.knockdowns.start_knockdowns``): no control could have kept it up, and it is counted
apart from the capsizes and, in "of those standing", from the boats that had a chance to arrive.

The directions are measured from the wind's long-run mean direction: the mean over all boats and over the
whole run. Not from the mean at t = 0: the wind model's phases phi_k = 2 pi r2 / r1 are not uniform (small
phases are more likely), so at t = 0 the boats' winds lean to one side on average, a lean that is gone
within about a minute (docs/model.md).
"""

import argparse
import json
import math
import time
from dataclasses import fields

import numpy as np

from taichi_sail.analysis.knockdowns import start_knockdowns
from taichi_sail.control.settings import AutopilotSettings
from taichi_sail.engines import runtime
from taichi_sail.engines.api import ARRIVED, CAPSIZED, RUNNING, EnsembleSetup
from taichi_sail.model.params import BoatParams, WindParams

WIND_PRESETS = {"4": WindParams(4.0, 0.5, 0.2), "8": WindParams(8.0, 1.0, 0.2), "12": WindParams(12.0, 1.5, 0.2)}
"""The acceptance's winds by mean speed, m/s: the speed's spread grows with the mean."""

TARGET_DISTANCE = 300.0
EARLY = 1800.0
"""s: the time by which off-wind and beam targets are to be reached."""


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
    """The comma-separated wind speeds of ``option``, m/s; a speed that is not a number in the spec's
    range [4, 12] ends the tool with parser.error."""
    speeds = []
    for item in text.split(","):
        try:
            speed = float(item)
        except ValueError:
            parser.error(f"{option}: {item!r} is not a number; expected comma-separated m/s in [4, 12]")
        if not 4.0 <= speed <= 12.0:
            parser.error(f"{option}: {speed:g} is outside the spec's range; expected m/s in [4, 12]")
        speeds.append(speed)
    return speeds


def wind_from_arg(parser: argparse.ArgumentParser, text: str) -> WindParams:
    """A ``WIND_PRESETS`` key or MEAN,STD,DIR_STD; anything else ends the tool with parser.error."""
    if text in WIND_PRESETS:
        return WIND_PRESETS[text]
    try:
        values = [float(v) for v in text.split(",")]
        if len(values) != 3:
            raise ValueError(f"{len(values)} numbers")
        return WindParams(*values)
    except (TypeError, ValueError) as err:
        parser.error(f"--wind: {text!r}: {err}; expected one of {', '.join(WIND_PRESETS)} or MEAN,STD,DIR_STD "
                     "within the spec's ranges")


def ints_from_arg(parser: argparse.ArgumentParser, text: str, option: str, low: int, high: int) -> list[int]:
    """Comma-separated integers in [low, high]; anything else ends the tool with parser.error."""
    try:
        values = [int(v) for v in text.split(",")]
    except ValueError:
        parser.error(f"{option}: {text!r} is not a comma-separated list of integers")
    for v in values:
        if not low <= v <= high:
            parser.error(f"{option}: {v} is outside [{low}, {high}]")
    return values


def run_one(wind: WindParams, seed: int, boats: int, duration: float, directions_deg, settings, angles,
            make_engine) -> dict:
    """One acceptance run (one wind, one seed): per direction, the per-boat outcomes as lists."""
    n = len(directions_deg) * boats
    setup = EnsembleSetup.build(n, wind=wind, seed=seed)
    knocked = start_knockdowns(setup, make_engine)
    e = make_engine(setup, settings)
    wind_from = long_run_wind_direction(e, duration)
    k = np.repeat(np.arange(len(directions_deg)), boats)
    a = wind_from + np.radians(np.asarray(directions_deg, dtype=float))[k]
    tx, ty = TARGET_DISTANCE * np.cos(a), TARGET_DISTANCE * np.sin(a)
    e.set_polar_angles(angles)
    e.set_autopilot(True, tx, ty)
    t0 = time.perf_counter()
    e.advance(int(round(min(EARLY, duration) / setup.dt)))
    early = e.get("status") == ARRIVED
    if duration > EARLY:
        e.advance(int(round((duration - EARLY) / setup.dt)))
    s = e.snapshot()
    wall = time.perf_counter() - t0
    out = {"wind": [wind.mean, wind.std, wind.dir_std], "seed": seed, "boats": boats, "duration": duration,
           "wall_s": wall, "wind_from_deg": math.degrees(wind_from), "directions": {}}
    d = np.hypot(tx - s["x"], ty - s["y"])
    elapsed = np.where(s["status"] == ARRIVED, s["stop_time"], duration)
    for j, deg in enumerate(directions_deg):
        m = k == j
        out["directions"][str(deg)] = {
            "arrived_early": early[m].tolist(), "arrived": (s["status"][m] == ARRIVED).tolist(),
            "capsized": ((s["status"][m] == CAPSIZED) & ~knocked[m]).tolist(),
            "start_knockdown": ((s["status"][m] == CAPSIZED) & knocked[m]).tolist(),
            "running": (s["status"][m] == RUNNING).tolist(),
            "stop_time": np.where(s["status"][m] == ARRIVED, s["stop_time"][m], np.nan).tolist(),
            "tacks": s["tacks"][m].tolist(), "vmg": ((TARGET_DISTANCE - d[m]) / elapsed[m]).tolist()}
    return out


def arrived_of_those_standing(outcomes: dict) -> float:
    """% of the boats not knocked down at the start that arrived by EARLY (nan if none stood)."""
    standing = ~np.asarray(outcomes["start_knockdown"], dtype=bool)
    arrived = np.asarray(outcomes["arrived_early"], dtype=bool)
    return float(arrived[standing].mean()) * 100.0 if standing.any() else float("nan")


def shares(outcomes: dict) -> dict:
    """The outcome shares (%), the arrivals of those standing (%) and the mean VMG (m/s) of a set of boats."""
    out = {key: float(np.mean(outcomes[key])) * 100.0 for key in
           ("arrived_early", "arrived", "capsized", "start_knockdown", "running")}
    return out | {"arrived_standing": arrived_of_those_standing(outcomes), "vmg": float(np.mean(outcomes["vmg"]))}


def summarize(runs: list[dict]) -> dict:
    """Per (wind, direction): pooled shares (%), median arrival time s, median tacks, mean VMG m/s, and the
    per-seed values of each share (for the spread)."""
    table = {}
    for run in runs:
        for deg, r in run["directions"].items():
            row = table.setdefault((tuple(run["wind"]), int(deg)), {"seeds": [], "pooled": {}})
            row["seeds"].append(shares(r))
            for key, values in r.items():
                row["pooled"].setdefault(key, []).extend(values)
    for row in table.values():
        p = row["pooled"]
        times = np.asarray(p["stop_time"], dtype=float)
        row["summary"] = shares(p)
        row["summary"]["median_time"] = float(np.nanmedian(times)) if np.isfinite(times).any() else float("nan")
        row["summary"]["tacks"] = float(np.median(p["tacks"]))
        row["summary"]["boats"] = len(p["arrived"])
    return table


def format_table(table: dict, duration: float, markdown: bool) -> str:
    """The summary as text (or a markdown table): one row per wind and direction."""
    head = ["wind", "dir deg", "boats", f"arrived by {EARLY:.0f} s %", f"by {duration:.0f} s %", "capsized %",
            "start knockdowns %", "still sailing %", f"of those standing, by {EARLY:.0f} s %", "median time s",
            "tacks", "VMG m/s"]
    lines = []
    if markdown:
        lines += ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    else:
        lines.append("  ".join(head))
    def cell(row, key, digits=1):
        """The pooled value, and the range over seeds where there are several."""
        value = f"{row['summary'][key]:.{digits}f}"
        if len(row["seeds"]) > 1:
            values = [x[key] for x in row["seeds"]]
            value += f" [{min(values):.{digits}f}, {max(values):.{digits}f}]"
        return value

    for (wind, deg), row in sorted(table.items()):
        s = row["summary"]
        cells = [f"{wind[0]:g} / {wind[1]:g} / {wind[2]:g}", str(deg), str(s["boats"]), cell(row, "arrived_early"),
                 cell(row, "arrived"), cell(row, "capsized"), cell(row, "start_knockdown"), cell(row, "running"),
                 cell(row, "arrived_standing"), f"{s['median_time']:.0f}", f"{s['tacks']:.0f}", cell(row, "vmg", 3)]
        lines.append(("| " + " | ".join(cells) + " |") if markdown else "  ".join(cells))
    return "\n".join(lines)


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--boats", type=int, default=256, help="boats per direction (default 256)")
    ap.add_argument("--duration", type=float, default=3600.0, help="s sailed (default 3600)")
    ap.add_argument("--seeds", default="1", help="comma-separated seeds (default 1)")
    ap.add_argument("--wind", action="append", default=[], metavar="PRESET|MEAN,STD,DIR_STD",
                    help=f"a preset ({', '.join(WIND_PRESETS)} m/s) or MEAN,STD,DIR_STD; repeatable (default 8)")
    ap.add_argument("--directions", default="0,45,90,135,180,225,270,315",
                    help="target directions, deg from the wind (default every 45)")
    ap.add_argument("--setting", action="append", default=[], metavar="NAME=VALUE")
    ap.add_argument("--json", help="write every boat's outcome and the summary here")
    ap.add_argument("--markdown", help="write the summary table here as markdown")
    args = ap.parse_args()
    settings = settings_from_args(ap, args.setting)
    winds = [wind_from_arg(ap, w) for w in (args.wind or ["8"])]
    seeds = ints_from_arg(ap, args.seeds, "--seeds", 0, 2**31)
    directions = ints_from_arg(ap, args.directions, "--directions", 0, 359)
    if not 1 <= args.boats <= 100000:
        ap.error(f"--boats: {args.boats} is outside [1, 100000]")
    if not 60.0 <= args.duration <= 36000.0:
        ap.error(f"--duration: {args.duration:g} is outside [60, 36000] s")
    runtime.init("cpu", "f64")
    from taichi_sail.analysis.polar import autopilot_angles
    from taichi_sail.engines.taichi_engine import TaichiEnsemble

    def make_engine(setup, s=None):
        return TaichiEnsemble(setup, settings=s)

    angles = autopilot_angles([BoatParams()], TaichiEnsemble, settings=settings)[0]  # heel_limit shapes the polar
    runs = []
    for wind in winds:
        for seed in seeds:
            run = run_one(wind, seed, args.boats, args.duration, directions, settings, angles, make_engine)
            runs.append(run)
            print(f"wind {wind.mean:g} / {wind.std:g} / {wind.dir_std:g}, seed {seed}: {run['wall_s']:.0f} s wall, "
                  f"wind from {run['wind_from_deg']:.2f} deg (long-run mean)", flush=True)
    table = summarize(runs)
    print(format_table(table, args.duration, markdown=False))
    if args.markdown:
        with open(args.markdown, "w") as f:
            f.write(format_table(table, args.duration, markdown=True) + "\n")
    if args.json:
        with open(args.json, "w") as f:
            json.dump({"settings": {fl.name: getattr(settings, fl.name) for fl in fields(settings)}, "runs": runs,
                       "summary": [{"wind": list(w), "direction": d, **row["summary"]}
                                   for (w, d), row in sorted(table.items())]}, f)


if __name__ == "__main__":
    main()
