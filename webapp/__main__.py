"""``python -m webapp [--host H] [--port P]``: the browser app without the rest of ``taichi-sail``."""

import argparse
import sys

from taichi_sail.cli.common import run_command

from .cli import register


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="taichi-sail")
    register(parser.add_subparsers(dest="command", required=True))
    args = parser.parse_args(["ui", *(sys.argv[1:] if argv is None else argv)])
    return run_command(args.func, args)


if __name__ == "__main__":
    sys.exit(main())
