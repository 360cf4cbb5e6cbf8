#!/usr/bin/env bash
# The full test run: set-up (idempotent, cached), then every Rust test against the real
# MuJoCo, renderer and ONNX Runtime, then the Python/gymnasium tests. Used verbatim by .ci/run.
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
bash scripts/setup.sh
# shellcheck disable=SC1091
source "${RMI_CACHE:-$HOME/.cache/rmi}/env.sh"
cargo build --all-targets --locked
cargo test --locked --no-fail-fast -- --test-threads=2
# The MuJoCo 2.2.2 backend (`--no-default-features`): the simulator layer's tests, whose
# FFI differs between the two versions (the rest of rmi sits on the same safe layer).
cargo test --locked --no-default-features --test sim_model --test sim_guard -- --test-threads=2
bash scripts/python_tests.sh
