#!/usr/bin/env bash
# Idempotent setup for a fresh machine: system packages (Debian, if missing and root),
# a virtual environment in .venv with the pinned dependencies, and the FMUs in build/.
#
# Only what is out of date is redone: the pip install when pyproject.toml changed since the last
# install (its sha256 is kept in .venv/.setup-pyproject.sha256), the FMU build when a file in
# fmu_src/ or build_tools/ changed since the last build (a content hash in
# build/.setup-sources.sha256) or a built FMU is missing.
#
#   bash scripts/setup.sh           set up / bring up to date
#   bash scripts/setup.sh --check   only report what is out of date (exit 1 if anything is)
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."

CHECK=0
case "${1:-}" in
  "") ;;
  --check) CHECK=1 ;;
  *) echo "setup: unknown option ${1}: use no option or --check" >&2; exit 2 ;;
esac

# ---- Debian packages: "command-that-must-exist:package", one per line; append here ----------
DEBIAN_PACKAGES=(
  "gcc:gcc"
  "valgrind:valgrind"
  "cmake:cmake"
  # cross compilers of the FMU binaries (win64, aarch64-linux) and Wine / qemu-user to test them
  "x86_64-w64-mingw32-gcc:gcc-mingw-w64-x86-64"
  "/usr/lib/wine/wine64:wine64"
  "aarch64-linux-gnu-gcc:gcc-aarch64-linux-gnu"
  "qemu-aarch64:qemu-user"
)
# ---- end of the Debian package list -----------------------------------------------------------

need_apt=()
for entry in "${DEBIAN_PACKAGES[@]}"; do
  command -v "${entry%%:*}" >/dev/null 2>&1 || need_apt+=("${entry#*:}")
done
# Debian's python3 has no venv/ensurepip without python3-venv
"${PYTHON:-python3}" -c "import ensurepip, venv" >/dev/null 2>&1 || need_apt+=(python3-venv)

PYPROJECT_STAMP=.venv/.setup-pyproject.sha256
SOURCES_STAMP=build/.setup-sources.sha256
# the outputs of `python -m build_tools` that must exist
BUILT=(build/fmus/TMDCVT.fmu build/fmus/MainStructure.fmu build/fmus/CoupledRig.fmu
       build/fmus/CVTController.fmu build/fmus/RigEffects.fmu build/fmus/fmi3/TMDCVT.fmu
       build/fmus/fmi3/MainStructure.fmu build/fmus/fmi3/CoupledRig.fmu
       build/fmus/fmi3/CVTController.fmu build/fmus/fmi3/RigEffects.fmu build/CoupledRig.ssp)

pyproject_hash() { sha256sum pyproject.toml | cut -d' ' -f1; }
sources_hash() {
  # names and contents of every file in fmu_src/ and build_tools/ (bytecode caches excluded)
  find fmu_src build_tools -type f ! -path '*/__pycache__/*' ! -name '*.pyc' -print0 \
    | LC_ALL=C sort -z | xargs -0 sha256sum | sha256sum | cut -d' ' -f1
}
venv_current() {
  [ -x .venv/bin/python ] && [ -f "$PYPROJECT_STAMP" ] \
    && [ "$(cat "$PYPROJECT_STAMP")" = "$(pyproject_hash)" ]
}
fmus_current() {
  local f
  for f in "${BUILT[@]}"; do [ -f "$f" ] || return 1; done
  [ -f "$SOURCES_STAMP" ] && [ "$(cat "$SOURCES_STAMP")" = "$(sources_hash)" ]
}

if [ "$CHECK" = 1 ]; then
  stale=0
  if [ ${#need_apt[@]} -gt 0 ]; then
    echo "setup: missing Debian packages: ${need_apt[*]}"; stale=1
  fi
  if venv_current; then
    echo "setup: .venv up to date with pyproject.toml"
  else
    echo "setup: .venv needs an install (missing, or pyproject.toml changed)"; stale=1
  fi
  if fmus_current; then
    echo "setup: FMUs up to date with fmu_src/ and build_tools/"
  else
    echo "setup: FMUs need a build (missing, or fmu_src/ or build_tools/ changed)"; stale=1
  fi
  exit "$stale"
fi

if [ ${#need_apt[@]} -gt 0 ]; then
  if [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null 2>&1; then
    export DEBIAN_FRONTEND=noninteractive
    apt-get update -qq
    apt-get install -y -qq "${need_apt[@]}" >/dev/null
  else
    echo "setup: please install ${need_apt[*]} (Debian: apt-get install ${need_apt[*]})" >&2
    exit 1
  fi
fi

PY=${PYTHON:-python3}
if venv_current; then
  echo "setup: .venv up to date with pyproject.toml (no install)"
else
  if [ ! -x .venv/bin/python ]; then
    "$PY" -m venv .venv
  fi
  rm -f "$PYPROJECT_STAMP"
  .venv/bin/python -m pip install -q --upgrade pip >/dev/null
  .venv/bin/python -m pip install -q -e ".[test]"
  pyproject_hash > "$PYPROJECT_STAMP"
fi

if fmus_current; then
  echo "setup: FMUs up to date with fmu_src/ and build_tools/ (no build)"
else
  rm -f "$SOURCES_STAMP"
  .venv/bin/python -m build_tools
  sources_hash > "$SOURCES_STAMP"
fi
