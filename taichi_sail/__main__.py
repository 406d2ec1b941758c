import sys

from taichi_sail.cli.main import main

if __name__ == "__main__":  # not in the worker processes that a local Dask cluster spawns
    sys.exit(main())
