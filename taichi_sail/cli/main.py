"""``taichi-sail``: the command line. Subcommands outside ``taichi_sail`` (bridge,
estimation, the browser app) register through the ``taichi_sail.commands`` entry points."""

from __future__ import annotations

import argparse
import sys
from importlib import metadata

from taichi_sail import __version__
from taichi_sail.cli.common import run_command

BUILTIN = ("taichi_sail.cli.simulate", "taichi_sail.cli.bench", "taichi_sail.cli.ensemble", "taichi_sail.cli.views")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="taichi-sail", description=__doc__.split("\n")[0])
    parser.add_argument("--version", action="version", version=f"taichi-sail {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    import importlib

    for modname in BUILTIN:
        try:
            mod = importlib.import_module(modname)
        except ModuleNotFoundError as exc:
            if exc.name == modname:
                continue  # not written yet
            raise
        mod.register(sub)
    for ep in sorted(metadata.entry_points(group="taichi_sail.commands"), key=lambda e: e.name):
        try:
            ep.load()(sub)
        except (ImportError, AttributeError) as exc:
            # one broken plug-in must not take the others down
            print(f"taichi-sail: warning: subcommand {ep.name!r} unavailable ({exc})", file=sys.stderr)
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
