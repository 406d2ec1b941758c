"""How Taichi's CPU backend splits a launch's boats between the cores, and what that does to the polar's small
launches and to a large ensemble.

    .venv/bin/python tools/cpu_blocks.py --json docs/results/cpu_blocks.json

Taichi's default cuts a parallel loop into one block per thread of at least 512 iterations
(``make_cpu_multithreading_loop``), so that a launch of up to 512 boats runs on one core; taichi-sail turns that
off and uses blocks of ``runtime.CPU_BLOCK_BOATS`` boats. Each option runs in a process of its own with an empty
offline cache (its kernels compiled for it): heading-hold runs of the polar (60 s at its step) at each size of
``--sizes``, one-step and 50-step launches of 100,000 boats under the autopilot, and the autopilot's polar of the
reference boat (``polar.autopilot_polar``), with a hash of the polar's angles so that an option that changed the
numbers would show. Wall times: on a shared machine compare the rows of one run.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

CHILD = r"""
import hashlib, json, sys, time
import numpy as np
import taichi as ti
options = json.loads(sys.argv[1])
init = ti.init
ti.init = lambda *a, **kw: init(*a, **{**kw, **options})
from taichi_sail import progress
from taichi_sail.analysis import polar as P
from taichi_sail.control.settings import DEFAULT_ANGLES
from taichi_sail.engines import runtime
from taichi_sail.engines.api import EnsembleSetup
from taichi_sail.model.params import BoatParams
progress.set_mode("off")
runtime.init("cpu", "f64")
from taichi_sail.engines.taichi_engine import TaichiEnsemble

def make(setup, settings=None):
    return TaichiEnsemble(setup, settings)

design = [BoatParams()]
P._heading_hold(design, make, np.zeros(2, dtype=int), np.full(2, 8.0), np.full(2, 1.5), np.full(2, 0.6),
                np.zeros(2), 1.0, 0.5, P.POLAR_DT)  # the compile, untimed
out = {"heading_hold": {}, "ensemble": {}}
rng = np.random.default_rng(0)
steps = int(round(60.0 / P.POLAR_DT))
for n in json.loads(sys.argv[2]):
    twa, sail = np.radians(rng.choice(P.TWA_DEG, n)), np.radians(rng.choice(P.SAIL_DEG, n))
    speed = rng.choice([4.0, 6.0, 8.0, 10.0, 12.0], n)
    t0 = time.perf_counter()
    P._heading_hold(design, make, np.zeros(n, dtype=int), speed, twa, sail, np.zeros(n), 60.0, 30.0, P.POLAR_DT)
    out["heading_hold"][str(n)] = n * steps / (time.perf_counter() - t0)
big = TaichiEnsemble(EnsembleSetup.build(100_000, seed=0))
big.set_polar_angles(DEFAULT_ANGLES)
big.set_autopilot(True, -700.0, -700.0)
big.advance(1)
big.sync()
for per_launch, launches in ((1, 30), (50, 3)):
    t0 = time.perf_counter()
    for _ in range(launches):
        big.advance(per_launch)
    big.sync()
    out["ensemble"][str(per_launch)] = 100_000 * per_launch * launches / (time.perf_counter() - t0)
t0 = time.perf_counter()
polar = P.autopilot_polar(design, make)
out["polar_s"] = time.perf_counter() - t0
out["polar_boat_steps"] = polar.boat_steps
angles = P._angles_to_json(polar.autopilot_angles(0))
out["angles_sha256"] = hashlib.sha256(json.dumps(angles, sort_keys=True).encode()).hexdigest()[:16]
print(json.dumps(out))
"""

OPTIONS = {
    "Taichi's default (a block of at least 512 boats per thread)": {"make_cpu_multithreading_loop": True,
                                                                    "default_cpu_block_dim": 32},
    "blocks of 32 boats": {"default_cpu_block_dim": 32},
    "blocks of 8 boats (taichi-sail)": {},
    "blocks of 2 boats": {"default_cpu_block_dim": 2},
}
SIZES = (16, 50, 128, 471, 1110, 4440)


def measure(options: dict, sizes) -> dict:
    with tempfile.TemporaryDirectory(prefix="cpu-blocks-") as cache:
        env = dict(os.environ, TI_OFFLINE_CACHE_FILE_PATH=cache, ENABLE_TAICHI_HEADER_PRINT="0",
                   TAICHI_SAIL_PROGRESS="off")
        proc = subprocess.run([sys.executable, "-c", CHILD, json.dumps(options), json.dumps(list(sizes))],
                              capture_output=True, text=True, env=env)
    if proc.returncode != 0:
        raise SystemExit(f"cpu_blocks: {options} failed:\n{proc.stderr[-2000:]}")
    return json.loads(proc.stdout.strip().splitlines()[-1])


def markdown(report: dict) -> str:
    sizes = [str(n) for n in report["sizes"]]
    head = ["split"] + [f"{n} boats" for n in sizes] + ["1e5 boats, 1 step a launch", "1e5 boats, 50 steps",
                                                        "polar of one design", "same angles"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    first = report["rows"][0]["angles_sha256"]
    for r in report["rows"]:
        cells = [r["label"]] + [f"{r['heading_hold'][n] / 1e6:.2f}" for n in sizes]
        cells += [f"{r['ensemble'][k] / 1e6:.2f}" for k in ("1", "50")]
        cells += [f"{r['polar_s']:.1f} s", "yes" if r["angles_sha256"] == first else "NO"]
        lines.append("| " + " | ".join(cells) + " |")
    lines += ["", f"M boat-steps/s (wall) of the polar's heading-hold runs (60 s at its step) and of the default "
                  f"ensemble under the autopilot; the polar's wall seconds. {report['cpu']}, {report['cpu_count']} "
                  f"cores, load average {report['load_average'][0]:.2f} before and {report['load_average'][1]:.2f} "
                  f"after, {report['date']}."]
    return "\n".join(lines)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--sizes", default=",".join(map(str, SIZES)), help="boats per heading-hold launch, comma-separated")
    p.add_argument("--json", default=None, help="write the numbers here")
    args = p.parse_args(argv)
    try:
        sizes = [int(s) for s in args.sizes.split(",")]
        if not sizes or min(sizes) < 1:
            raise ValueError
    except ValueError:
        print(f"cpu_blocks: error: --sizes: {args.sizes!r}; expected positive integers separated by commas",
              file=sys.stderr)
        return 2
    from taichi_sail.engines import devices

    before = os.getloadavg()[0]
    rows = []
    for label, options in OPTIONS.items():
        rows.append({"label": label, "options": options, **measure(options, sizes)})
        print(json.dumps(rows[-1]), file=sys.stderr)
    report = {"rows": rows, "sizes": sizes, "date": time.strftime("%Y-%m-%d"), "cpu": devices.cpu_name(),
              "cpu_count": os.cpu_count(), "load_average": [before, os.getloadavg()[0]]}
    print(markdown(report))
    if args.json:
        Path(args.json).write_text(json.dumps(report, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
