"""``taichi-sail simulate``: one boat, fixed commanded controls, a CSV trajectory."""

from __future__ import annotations

import math
import sys

import numpy as np

from taichi_sail.cli.common import (
    UsageError,
    add_boat_options,
    add_engine_options,
    add_wind_options,
    boat_from_args,
    integer,
    make_engine,
    number,
    wind_from_args,
)
from taichi_sail.engines.api import DEFAULT_DT, RUNNING, STATUS_NAMES, EnsembleSetup
from taichi_sail.errors import ParameterError
from taichi_sail.model.params import check_real

CSV_HEADER = "t,x,y,vx,vy,alpha,alpha_dot,beta,beta_dot,rudder,sail,wind_x,wind_y"


def register(sub) -> None:
    p = sub.add_parser("simulate", help="one boat, fixed controls, CSV trajectory",
                       description="Simulate one boat with fixed commanded rudder and sail; write a CSV trajectory.")
    add_boat_options(p)
    add_wind_options(p)
    g = p.add_argument_group("wind realization")
    x = g.add_mutually_exclusive_group()
    x.add_argument("--seed", type=integer, default=0, help="randoms seed (default 0)")
    x.add_argument("--wind-randoms", metavar="FILE.npy", help="explicit randoms, shape (2, 2, 16)")
    c = p.add_argument_group("controls (commanded; the actuators slew toward them)")
    c.add_argument("--rudder", type=number, default=0.0, help="rudder gamma, rad, |gamma| <= pi/4 (default 0)")
    c.add_argument("--sail", type=number, default=math.pi / 4, help="sail delta, rad, |delta| <= pi/2 (default pi/4)")
    r = p.add_argument_group("run")
    r.add_argument("--duration", type=number, default=60.0, help="simulated seconds (default 60)")
    r.add_argument("--dt", type=number, default=DEFAULT_DT, help=f"RK4 step, s (default {DEFAULT_DT})")
    r.add_argument("--every", type=integer, default=25, help="write a row every K steps (default 25)")
    add_engine_options(p)
    p.add_argument("--out", default="-", help="CSV file (default stdout)")
    p.set_defaults(func=run)


def load_randoms(path: str) -> np.ndarray:
    try:
        r = np.load(path, allow_pickle=False)
    except (OSError, ValueError) as exc:
        raise UsageError(f"--wind-randoms: cannot read {path!r} as a .npy array ({exc})") from None
    if r.shape != (2, 2, 16):
        raise ParameterError("--wind-randoms", f"array of shape {r.shape}", "shape (2, 2, 16)")
    return r


def trajectory_rows(ens, duration: float, every: int):
    """Yield (t, state..., rudder, sail, wind_x, wind_y) rows of boat 0 every ``every`` steps."""
    n_steps = int(round(duration / ens.dt))
    done = 0
    while True:
        s = ens.state()[0]
        w = ens.wind_at()[0]
        yield [ens.t, *s, ens.get("rudder")[0], ens.get("sail")[0], *w]
        if done >= n_steps or ens.get("status")[0] != RUNNING:
            return
        k = min(every, n_steps - done)
        ens.advance(k)
        done += k


def run(args) -> int:
    boat = boat_from_args(args)
    wind = wind_from_args(args)
    lim_rudder = check_real("--rudder", args.rudder, -math.pi / 4, math.pi / 4)
    lim_sail = check_real("--sail", args.sail, -math.pi / 2, math.pi / 2)
    duration = check_real("--duration", args.duration, 0.0, 1e6)
    if args.every < 1:
        raise ParameterError("--every", args.every, "an integer >= 1")
    randoms = load_randoms(args.wind_randoms) if args.wind_randoms else None
    setup = EnsembleSetup.build(1, boat, wind, seed=args.seed, randoms=randoms, dt=args.dt)
    ens = make_engine(args, setup)
    ens.command(rudder=lim_rudder, sail=lim_sail)

    def write(fh):
        fh.write(CSV_HEADER + "\n")
        for row in trajectory_rows(ens, duration, args.every):
            fh.write(",".join(repr(float(v)) for v in row) + "\n")

    if args.out == "-":
        write(sys.stdout)
        sys.stdout.flush()
    else:
        from taichi_sail.cli.output import atomic_text

        with atomic_text(args.out) as fh:
            write(fh)
    status = int(ens.get("status")[0])
    if status != RUNNING:
        print(f"taichi-sail: boat {STATUS_NAMES[status]} at t = {ens.get('stop_time')[0]:.3f} s",
              file=sys.stderr)
    return 0
