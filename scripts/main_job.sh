#!/usr/bin/env bash
# Set up (idempotent), build the FMUs, co-simulate the rig and reproduce the paper's FRCs
# into the output folder (default: out/). Re-running replaces the earlier results (--overwrite).
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
OUT=${1:-out}
bash scripts/setup.sh
mkdir -p "$OUT"
.venv/bin/python -m pyfmu_wrapper rig --out "$OUT/rig" --overwrite
.venv/bin/python -m pyfmu_wrapper paper --out "$OUT/paper" --overwrite
