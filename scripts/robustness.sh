#!/usr/bin/env bash
# Robustness of RM inference: for each task and each of N demo seeds (start layout drawn
# layouts), record the paper's demonstration set, infer with automatic parameters, and
# count how often the inferred RM is isomorphic to the ground truth.
# Usage: scripts/robustness.sh [N=10] [RADIUS=0.01] [TASK...]
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
N="${1:-10}"; RADIUS="${2:-0.01}"; shift 2 || true
TASKS=("$@"); [ "${#TASKS[@]}" -gt 0 ] || TASKS=(stack2 place2 pyramid3 stack3 place3)
cargo build --release --quiet
BIN=target/release/rmi
WORK="$(mktemp -d)"; trap 'rm -rf "$WORK"' EXIT
printf '%-10s %s\n' task "exact RMs of $N seeds (start radius $RADIUS m)"
for t in "${TASKS[@]}"; do
  ok=0; failed=()
  for s in $(seq 0 $((N - 1))); do
    d="$WORK/$t-$s"
    "$BIN" demos --task "$t" --out "$d/demos" --seed "$s" --start-radius "$RADIUS" >/dev/null 2>&1
    if "$BIN" infer --demos "$d/demos" --out "$d/rm" >/dev/null 2>&1 &&
       "$BIN" compare --rm "$d/rm/rm.json" --demos "$d/demos" | tail -n 1 | grep -q '"isomorphic":true'; then
      ok=$((ok + 1))
    else
      failed+=("$s")
    fi
    rm -rf "$d"
  done
  printf '%-10s %d/%d%s\n' "$t" "$ok" "$N" "${failed:+  (failed seeds: ${failed[*]})}"
done
