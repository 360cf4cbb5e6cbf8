#!/usr/bin/env bash
# Lays the v3 learning runs of docs/runs out as rmi experiment's grid
# (DIR/<task>/<agent>/seed-<k>/eval.csv) and draws its report (DIR/figure.png, DIR/summary.csv)
# with `rmi experiment --report`, so the runs trained one by one with `rmi train` get the
# paper's Fig. 4 layout and the grid's table.
#   scripts/grid_from_runs.sh DIR
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
g=${1:?usage: scripts/grid_from_runs.sh DIR (a new folder for the grid layout)}
mkdir -p "$g"
for t in stack2 place2 pyramid3 stack3 place3; do
  for a in inferred ground-truth; do
    for r in docs/runs/"$t"-v3/"$a"-seed*; do
      [ -f "$r/done" ] || continue
      d="$g/$t/$a/seed-${r##*seed}"
      mkdir -p "$d"
      cp "$r/eval.csv" "$r/done" "$d/"
    done
  done
done
printf '{"tasks":["stack2","place2","pyramid3","stack3","place3"]}\n' > "$g/experiment.json"
"${RMI:-target/release/rmi}" experiment --report "$g"
