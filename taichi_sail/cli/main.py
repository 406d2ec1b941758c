"""``taichi-sail``: the command line. Subcommands outside ``taichi_sail`` (bridge,
estimation, the browser app) register through the ``taichi_sail.commands`` entry points."""

from __future__ import annotations

import argparse
import importlib
import sys
from importlib import metadata

from taichi_sail import __version__
from taichi_sail.cli.common import run_command

DESCRIPTION = ("taichi-sail: a 4-degree-of-freedom sailboat simulator. Ensembles of boats in stochastic wind, "
               "polars and design sweeps, a MAVLink bridge, wind estimation and a browser app.")

BUILTIN = ("taichi_sail.cli.simulate", "taichi_sail.cli.bench", "taichi_sail.cli.ensemble", "taichi_sail.cli.views")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="taichi-sail", description=DESCRIPTION)
    parser.add_argument("--version", action="version", version=f"taichi-sail {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for modname in BUILTIN:
        importlib.import_module(modname).register(sub)
    for ep in sorted(metadata.entry_points(group="taichi_sail.commands"), key=lambda e: e.name):
        ep.load()(sub)
    return parser


def main(argv=None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    return run_command(args.func, args)


if __name__ == "__main__":
    sys.exit(main())
