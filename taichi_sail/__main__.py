import sys

from taichi_sail.cli.main import main

sys.exit(main())
