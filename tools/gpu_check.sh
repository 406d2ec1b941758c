#!/usr/bin/env bash
# The GPU check (tools/gpu_check.py): ./tools/gpu_check.sh [--arch cpu --quick] [--out DIR]
set -euo pipefail
cd "$(dirname "$0")/.."
PY=.venv/bin/python
[ -x "$PY" ] || PY=python3
exec "$PY" tools/gpu_check.py "$@"
