"""``taichi-sail views``: side, front and top view drawings of a boat, SVG and PNG."""

from __future__ import annotations

import contextlib
import os
import sys
import tempfile
from pathlib import Path

from taichi_sail.cli.common import (
    UsageError,
    add_boat_options,
    add_wind_options,
    boat_from_args,
    integer,
    number,
    point,
    target_from_args,
    wind_from_args,
)
from taichi_sail.cli.output import atomic_text, prepare_out_dir
from taichi_sail.model.params import check_real

DEFAULT_TARGET = (0.0, -100.0)
"""Target drawn in top.svg when --target is not given, m: 100 m straight ahead of the start
(a beam reach in the mean wind, which comes from world +x)."""


def register(sub) -> None:
    p = sub.add_parser("views", help="side, front and top view drawings (SVG and PNG)",
                       description="Draw the boat to scale: side.svg and front.svg from the boat parameters, "
                                   "top.svg at the start state with the target and the wind at t = 0, and a "
                                   "PNG copy of each.")
    add_boat_options(p)
    add_wind_options(p)
    g = p.add_argument_group("top view")
    g.add_argument("--target", type=point, default=DEFAULT_TARGET, metavar="X,Y",
                   help="target position, m (default 0,-100)")
    g.add_argument("--seed", type=integer, default=0, help="wind randoms seed for the wind arrow (default 0)")
    g.add_argument("--roll", type=number, default=0.0, help="heel drawn in front.svg and top.svg, rad (default 0)")
    p.add_argument("--png-scale", type=number, default=2.0, help="PNG pixels per SVG pixel (default 2)")
    p.add_argument("--no-png", action="store_true", help="write the SVG files only")
    p.add_argument("--out", required=True, metavar="DIR", help="output directory (created if missing)")
    p.set_defaults(func=run)


def render_all(boat, wind_xy, target, roll: float = 0.0) -> dict[str, str]:
    """The three drawings as SVG text, by file stem."""
    from taichi_sail.render import views

    state = views.start_top_state()
    state["beta"] = roll
    return {
        "side": views.side_view(boat),
        "front": views.front_view(boat, roll=roll),
        "top": views.top_view(boat, state, target=target, wind=wind_xy,
                              label=f"start state; target {target[0]:g}, {target[1]:g} m"),
    }


def _atomic_png(svg: str, path: Path, scale: float) -> None:
    from taichi_sail.render.views import svg_to_png

    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".part", dir=path.parent)
    os.close(fd)
    try:
        svg_to_png(svg, tmp, scale=scale)
        os.chmod(tmp, _umask_mode())
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise


def _umask_mode() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return 0o666 & ~mask


def run(args) -> int:
    import numpy as np

    from taichi_sail.model.wind import draw_randoms, frequencies_and_phases, wind_velocity

    boat = boat_from_args(args)
    wind = wind_from_args(args)
    target = target_from_args(args)
    roll = check_real("--roll", args.roll, -1.5, 1.5)
    png_scale = check_real("--png-scale", args.png_scale, 0.25, 8.0)
    omega, phase = frequencies_and_phases(draw_randoms(args.seed, 1))
    w = wind_velocity(0.0, omega, phase, np.array([wind.mean]), np.array([wind.std]), np.array([wind.dir_std]))[0]
    drawings = render_all(boat, (float(w[0]), float(w[1])), target, roll)
    out = prepare_out_dir(args.out)
    png = not args.no_png
    if png:
        try:
            import cairosvg  # noqa: F401
        except (ImportError, OSError) as exc:
            raise UsageError(f"PNG output needs CairoSVG and the libcairo2 library ({exc}); "
                             "install them or pass --no-png") from None
    for stem, svg in drawings.items():
        with atomic_text(out / f"{stem}.svg") as fh:
            fh.write(svg)
        os.chmod(out / f"{stem}.svg", _umask_mode())  # mkstemp makes 0600; these are for sharing
        if png:
            _atomic_png(svg, out / f"{stem}.png", png_scale)
    written = [f"{s}.svg" for s in drawings] + ([f"{s}.png" for s in drawings] if png else [])
    print(f"wrote {', '.join(written)} to {out}")
    return 0


def main(argv=None) -> int:
    """``python -m taichi_sail.cli.views [options]``: the same command without the other subcommands."""
    import argparse

    from taichi_sail.cli.common import run_command

    parser = argparse.ArgumentParser(prog="taichi-sail")
    register(parser.add_subparsers(dest="command", required=True))
    args = parser.parse_args(["views", *(sys.argv[1:] if argv is None else argv)])
    return run_command(args.func, args)


if __name__ == "__main__":
    sys.exit(main())
