#!/usr/bin/env bash
# Builds the rmi_gym wheel (cargo feature `python`) with maturin, installs it into the project's venv and runs the Python tests.
# The wheel links the system MuJoCo/EGL libraries that setup.sh installs (not bundled: a local wheel, tag linux).
# Usage: bash scripts/python_tests.sh [pytest args...]; RMI_PY_PROFILE=release for an optimised build (default: dev,
# which shares target/ with cargo build).
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
CACHE="${RMI_CACHE:-$HOME/.cache/rmi}"
[ -f "$CACHE/env.sh" ] || bash scripts/setup.sh
# shellcheck disable=SC1091
source "$CACHE/env.sh"
VENV="$RMI_CACHE/venv"
PY="$VENV/bin/python"
log() { printf '[python_tests] %s\n' "$*" >&2; }

# Build and test tools, installed once (setup.sh installs the same; this covers older venvs).
if ! "$PY" -c 'import maturin, gymnasium, pytest' 2>/dev/null; then
  log "installing maturin, gymnasium, pytest into $VENV"
  "$VENV/bin/pip" install -q maturin gymnasium pytest
fi

PROFILE="${RMI_PY_PROFILE:-dev}"
WHEELS="target/wheels"
rm -f "$WHEELS"/rmi_gym-*.whl
log "building the wheel (profile $PROFILE)"
export PYO3_PYTHON="$PY"
VIRTUAL_ENV="$VENV" PATH="$VENV/bin:$PATH" \
  "$VENV/bin/maturin" build --profile "$PROFILE" --interpreter "$PY" --out "$WHEELS" --locked \
    --compatibility linux --auditwheel skip
"$VENV/bin/pip" install -q --force-reinstall --no-deps "$WHEELS"/rmi_gym-*.whl

log "running pytest"
# From python/tests, so `import rmi_gym` finds the installed wheel, not the source folder.
cd python/tests
exec "$PY" -m pytest -q -p no:cacheprovider "$@" .
