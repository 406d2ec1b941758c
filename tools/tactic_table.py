"""The tactic ablation table of docs/autopilot.md, from acceptance runs (``tools/acceptance.py --json``).

For each tactic, the run with the autopilot as it is (``--base``) and the run with the tactic off
(``--off NAME=FILE``) over the same seeds; per wind speed and group of target directions it prints
the gain (base minus off: the mean over seeds and its range) of the share arrived by 1,800 s and of
the VMG toward the target, against the base's seed-to-seed spread (the range of its per-seed values),
and the change in capsizes the tactic makes. ``**`` marks a gain larger than the spread.

Usage: .venv/bin/python tools/tactic_table.py --base BASE.json --off "header tacks"=OFF.json ...
"""

import argparse
import json

import numpy as np

GROUPS = {"upwind (0, 45, 315)": (0, 45, 315), "beam (90, 270)": (90, 270), "off-wind (135, 180, 225)": (135, 180, 225)}


def load(path: str) -> dict:
    """(wind mean, direction deg) -> seed -> {"arr": % arrived by 1,800 s, "cap": % capsized, "vmg": m/s}."""
    out = {}
    for run in json.load(open(path))["runs"]:
        for deg, r in run["directions"].items():
            out.setdefault((run["wind"][0], int(deg)), {})[run["seed"]] = {
                "arr": 100.0 * np.mean(r["arrived_early"]), "cap": 100.0 * np.mean(r["capsized"]),
                "vmg": float(np.mean(r["vmg"]))}
    return out


def rows(base: dict, name: str, off: dict) -> list[str]:
    lines = []
    for wind in sorted({w for w, _ in off}):
        for group, dirs in GROUPS.items():
            keys = [(wind, d) for d in dirs if (wind, d) in off and (wind, d) in base]
            if not keys:
                continue
            seeds = sorted(set.intersection(*[set(off[k]) & set(base[k]) for k in keys]))

            def pooled(src, m, seed, keys=keys):
                return float(np.mean([src[k][seed][m] for k in keys]))

            res = {}
            for m in ("arr", "cap", "vmg"):
                gain = [pooled(base, m, s) - pooled(off, m, s) for s in seeds]
                values = [pooled(base, m, s) for s in seeds]
                res[m] = (np.mean(gain), min(gain), max(gain), max(values) - min(values))
            a, c, v = res["arr"], res["cap"], res["vmg"]

            def mark(x):
                return " **" if abs(x[0]) > x[3] else ""

            lines.append(f"| {name} | {wind:g} | {group} "
                         f"| {a[0]:+.1f} ({a[1]:+.1f} .. {a[2]:+.1f}) / {a[3]:.1f}{mark(a)} | {c[0]:+.1f} "
                         f"| {v[0]:+.3f} ({v[1]:+.3f} .. {v[2]:+.3f}) / {v[3]:.3f}{mark(v)} |")
    return lines


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--base", required=True)
    ap.add_argument("--off", action="append", default=[], metavar="NAME=FILE")
    args = ap.parse_args()
    base = load(args.base)
    print("| tactic | wind m/s | targets | arrived by 1,800 s: gain, points (per seed) / spread "
          "| capsized: change, points | VMG: gain, m/s (per seed) / spread |")
    print("|---|---|---|---|---|---|")
    for item in args.off:
        name, _, path = item.partition("=")
        if not path:
            ap.error(f"--off {item!r}: expected NAME=FILE")
        print("\n".join(rows(base, name, load(path))))


if __name__ == "__main__":
    main()
