#!/usr/bin/env bash
# Set up (idempotent), build the FMUs, co-simulate the rig and reproduce the paper's FRCs
# into the output folder (default: out/).
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
OUT=${1:-out}
bash scripts/setup.sh
.venv/bin/python -m pyfmu_wrapper rig --out "$OUT/rig"
.venv/bin/python -m pyfmu_wrapper paper --out "$OUT/paper"
