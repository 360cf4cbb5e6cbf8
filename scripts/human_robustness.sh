#!/usr/bin/env bash
# Robustness of RM inference to human-like demonstrations (`rmi demos --human` and each
# variation alone). Exact = `rmi compare` says the inferred RM is isomorphic to the task's
# ground truth (as scripts/robustness.sh checks it).
#
#   scripts/human_robustness.sh table N [TASK...]
#       --human on each task (default: the five built-in tasks and tasks/examples/*.toml)
#       over demo seeds 0..N-1; prints "exact/N" per task with the failed seeds.
#   scripts/human_robustness.sh sweep TASK N PER_ORDER FLAG VALUE...
#       one variation alone (FLAG is a `rmi demos` flag, e.g. --take-jitter), each VALUE
#       over seeds 0..N-1, PER_ORDER takes per sub-goal order; prints one line per value.
#
# Release build, runs one rmi process at a time. RMI_BIN overrides the binary;
# RMI_INFER_FLAGS adds flags to every `rmi infer` (e.g. "--embedder efficientnet-lite0").
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
BIN="${RMI_BIN:-target/release/rmi}"
[ -n "${RMI_BIN:-}" ] || cargo build --release --quiet
WORK="$(mktemp -d)"; trap 'rm -rf "$WORK"' EXIT

# exact TASK SEED PER_ORDER DEMO_FLAGS... -> exit 0 when the inferred RM is exact
exact() {
  local t="$1" s="$2" per="$3"; shift 3
  local d="$WORK/run"
  rm -rf "$d"
  "$BIN" demos --task "$t" --out "$d/demos" --seed "$s" --per-order "$per" "$@" >/dev/null 2>&1 || return 1
  # shellcheck disable=SC2086
  "$BIN" infer --demos "$d/demos" --out "$d/rm" ${RMI_INFER_FLAGS:-} >/dev/null 2>&1 || return 1
  "$BIN" compare --rm "$d/rm/rm.json" --demos "$d/demos" | tail -n 1 | grep -q '"isomorphic":true'
}

# row LABEL TASK N PER_ORDER DEMO_FLAGS...
row() {
  local label="$1" t="$2" n="$3" per="$4"; shift 4
  local ok=0 failed=() start=$SECONDS
  for s in $(seq 0 $((n - 1))); do
    if exact "$t" "$s" "$per" "$@"; then ok=$((ok + 1)); else failed+=("$s"); fi
  done
  printf '%-28s %-10s %2d/%-2d %5ds%s\n' "$label" "$(basename "$t" .toml)" "$ok" "$n" \
    $((SECONDS - start)) "${failed:+  (failed seeds: ${failed[*]})}"
}

case "${1:-}" in
  table)
    n="${2:-10}"; shift 2 || true
    tasks=("$@")
    [ "${#tasks[@]}" -gt 0 ] || tasks=(stack2 place2 pyramid3 stack3 place3 tasks/examples/*.toml)
    printf '%-28s %-10s %-5s %6s\n' variation task exact time
    for t in "${tasks[@]}"; do row "--human" "$t" "$n" 1 --human; done
    ;;
  sweep)
    t="$2" n="$3" per="$4" flag="$5"; shift 5
    printf '%-28s %-10s %-5s %6s   (%s takes per order)\n' variation task exact time "$per"
    for v in "$@"; do row "$flag $v" "$t" "$n" "$per" "$flag" "$v"; done
    ;;
  *)
    sed -n '2,17p' "$0"; exit 2
    ;;
esac
