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
#   scripts/human_robustness.sh cross N [TASK...]
#       the robustness table: each task (default as for `table`) x {--human, each of its
#       five variations alone at --human's value} over seeds 0..N-1. A task with one
#       sub-goal order is recorded with two takes per order, so that every cell has takes
#       that differ; prints one line per cell, then the grid as a markdown table.
#       RMI_CROSS_CELLS="FLAGS;FLAGS..." gives other columns (e.g. "--human --speed 0.5..1.6").
#
# Release build, runs one rmi process at a time. RMI_BIN overrides the binary;
# RMI_INFER_FLAGS adds flags to every `rmi infer` (e.g. "--embedder efficientnet-lite0");
# RMI_FIRST_SEED=K runs seeds K..K+N-1 instead of 0..N-1 (to extend a table).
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
  local first="${RMI_FIRST_SEED:-0}"
  for s in $(seq "$first" $((first + n - 1))); do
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
  cross)
    n="${2:-10}"; shift 2 || true
    tasks=("$@")
    [ "${#tasks[@]}" -gt 0 ] || tasks=(stack2 place2 pyramid3 stack3 place3 tasks/examples/*.toml)
    # --human's values (src/demo/dataset.rs, Variation::human), each alone.
    cells=("--human" "--take-jitter 0.01" "--rest-frames 15..45" "--speed 0.7..1.3"
      "--hesitation 0.3" "--pixel-noise 2")
    # RMI_CROSS_CELLS replaces the columns: `rmi demos` flags per column, split by ';'.
    [ -z "${RMI_CROSS_CELLS:-}" ] || IFS=';' read -r -a cells <<<"$RMI_CROSS_CELLS"
    printf '%-28s %-10s %-5s %6s\n' variation task exact time
    lines="$WORK/cells"; : >"$lines"
    for t in "${tasks[@]}"; do
      # Takes per order: two where the task has a single order (one take would leave
      # nothing to differ), else one.
      "$BIN" demos --task "$t" --out "$WORK/probe" --seed 0 --per-order 1 >/dev/null 2>&1 \
        || { echo "cannot record $t" >&2; exit 1; }
      per=1; [ "$(find "$WORK/probe" -maxdepth 1 -name 'demo_*' | wc -l)" -gt 1 ] || per=2
      rm -rf "$WORK/probe"
      for c in "${cells[@]}"; do
        # shellcheck disable=SC2086
        line="$(row "$c" "$t" "$n" "$per" $c)"
        echo "$line"
        printf '%s\t%s\t%s\n' "$c" "$(basename "$t" .toml)" \
          "$(echo "${line:${#c}}" | grep -o '[0-9]*/[0-9]*' | head -n 1)" >>"$lines"
      done
    done
    # The grid: a row per task, a column per variation.
    echo
    printf '| task |'; for c in "${cells[@]}"; do printf ' `%s` |' "$c"; done; echo
    printf '|---|'; for _ in "${cells[@]}"; do printf -- '---|'; done; echo
    for t in "${tasks[@]}"; do
      b="$(basename "$t" .toml)"
      printf '| %s |' "$b"
      for c in "${cells[@]}"; do
        printf ' %s |' "$(awk -F '\t' -v c="$c" -v b="$b" '$1 == c && $2 == b { print $3 }' "$lines")"
      done
      echo
    done
    ;;
  *)
    sed -n '2,21p' "$0"; exit 2
    ;;
esac
