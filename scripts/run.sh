#!/usr/bin/env bash
# The main job on its defaults: set-up (idempotent, cached), then `rmi run` (see README).
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
bash scripts/setup.sh
# shellcheck disable=SC1091
source "${RMI_CACHE:-$HOME/.cache/rmi}/env.sh"
cargo run --release --locked --quiet -- run "$@"
