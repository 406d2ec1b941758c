"""The measuring tools under tools/ refuse bad arguments before any work: exit 2, one line naming the value."""

import subprocess
import sys
from pathlib import Path

import pytest

TOOLS = Path(__file__).resolve().parent.parent / "tools"


@pytest.mark.parametrize("tool, args, names", [
    ("cpu_blocks.py", ["--sizes", "16,many"], "16,many"),
    ("cpu_blocks.py", ["--sizes", "0"], "'0'"),
    ("polar_methods.py", ["--spread", "-10"], "-10"),
    ("polar_methods.py", ["--lengths", "5:12"], "5:12"),
])
def test_a_bad_argument_exits_2_naming_it(tool, args, names):
    proc = subprocess.run([sys.executable, str(TOOLS / tool), *args], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2, proc.stderr
    assert names in proc.stderr and "Traceback" not in proc.stderr
