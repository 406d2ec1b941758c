"""``python -m bridge ...``: the same as ``taichi-sail bridge ...`` (the tests start it this way,
so they do not depend on every other subcommand's plug-in loading)."""

import argparse
import sys

from taichi_sail.cli.common import run_command

from .cli import register


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="taichi-sail")
    register(parser.add_subparsers(dest="command"))
    args = parser.parse_args(["bridge", *(sys.argv[1:] if argv is None else argv)])
    return run_command(args.func, args)


if __name__ == "__main__":
    sys.exit(main())
