#!/usr/bin/env bash
# Set up (idempotent) and run the whole test suite.
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
bash scripts/setup.sh
.venv/bin/python -m ruff check .
# -n auto: one pytest-xdist worker per core; --dist loadscope: a module (and its module
# fixtures) stays on one worker
.venv/bin/python -m pytest -q -n auto --dist loadscope "$@"
