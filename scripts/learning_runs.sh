#!/usr/bin/env bash
# The DQRM learning runs of docs/runs/README.md: for each task, record its demonstration set, infer its RM
# with automatic parameters, then train the inferred-RM and the ground-truth-RM agent on
# each seed (one ONNX Runtime thread per run), and draw each task's mean +- std curves.
#   scripts/learning_runs.sh OUT "stack2 place2" "0 1 2" EPISODES [extra rmi train flags]
set -euo pipefail
out=$1 tasks=$2 seeds=$3 episodes=$4
shift 4
rmi=${RMI:-target/release/rmi}
for t in $tasks; do
  d=$out/$t
  mkdir -p "$d"
  [ -f "$d/demos.done" ] || { rm -rf "$d/demos"; "$rmi" demos --task "$t" --out "$d/demos" && touch "$d/demos.done"; }
  [ -f "$d/rm/rm.json" ] || "$rmi" infer --demos "$d/demos" --out "$d/rm" --gamma 0.9
  for s in $seeds; do
    for a in inferred ground-truth; do
      r=$d/$a-seed$s
      [ -f "$r/done" ] && continue
      rm_arg=$d/rm; [ "$a" = ground-truth ] && rm_arg=ground-truth
      start=$(date +%s)
      "$rmi" train --task "$t" --rm "$rm_arg" --demos "$d/demos" --episodes "$episodes" \
        --seed "$s" --out "$r" --threads 1 "$@"
      echo "$(( $(date +%s) - start ))" > "$r/done"
    done
  done
  series=()
  for a in inferred ground-truth; do
    dirs=""
    for s in $seeds; do dirs=$dirs${dirs:+,}$d/$a-seed$s; done
    series+=("$a=$dirs")
  done
  "$rmi" plot --out "$d/$t.png" --title "$t" "${series[@]}"
done
