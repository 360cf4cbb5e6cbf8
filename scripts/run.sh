#!/usr/bin/env bash
# The main job on its defaults: set-up (idempotent, cached), the release binary, then `rmi run`
# (README, "What the main job leaves in out/"). Links the binary as ~/.cargo/bin/rmi.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$ROOT"
bash scripts/setup.sh
# shellcheck disable=SC1091
source "${RMI_CACHE:-$HOME/.cache/rmi}/env.sh"
cargo build --release --locked --quiet
mkdir -p "$HOME/.cargo/bin"
ln -sfn "$ROOT/target/release/rmi" "$HOME/.cargo/bin/rmi"
echo "[run] rmi is linked as ~/.cargo/bin/rmi: 'rmi --help' works from any folder" >&2
exec "$ROOT/target/release/rmi" run "$@"
