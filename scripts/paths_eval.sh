#!/usr/bin/env bash
# Held-out success of trained runs under perturbations, for each path rule of the greedy
# policy: the paper's `repeat`, `avoid-empty-picks` (rmi's default) and `keep-paths`.
#
#   bash scripts/paths_eval.sh OUT.csv RUN_DIR...
#
# Every run is evaluated with `rmi eval --episodes N` (default 20, RMI_EPISODES) on the same
# held-out layouts for each rule and each perturbation of RMI_PERTURB (default
# "none;hold:random:3;hold:random:5"); RMI_RULES picks the rules and RMI_FLAGS adds flags to
# every evaluation (e.g. "--resync"). One CSV row per (run, perturbation, rule, flags),
# appended to OUT.csv; a row already there is not evaluated again, so the script resumes.
# Per-episode rows go to OUT.csv's folder, one CSV per evaluation.
set -euo pipefail
out=${1:?usage: paths_eval.sh OUT.csv RUN_DIR...}
shift
[ $# -ge 1 ] || { echo "paths_eval.sh: no run folders given" >&2; exit 2; }
rmi=${RMI_BIN:-rmi}
episodes=${RMI_EPISODES:-20}
IFS=';' read -r -a perturbs <<< "${RMI_PERTURB:-none;hold:random:3;hold:random:5}"
IFS=' ' read -r -a rules <<< "${RMI_RULES:-repeat avoid-empty-picks keep-paths}"
IFS=' ' read -r -a extra <<< "${RMI_FLAGS:-}"
tag="${RMI_FLAGS:-}"
dir=$(dirname "$out")
mkdir -p "$dir/episodes"
[ -s "$out" ] || echo "run,perturbation,path_rule,flags,episodes,success_rate,total_reward_mean,placement_error_mean_m,steps_mean,wall_s" > "$out"
for run in "$@"; do
  [ -d "$run/checkpoint" ] || { echo "paths_eval.sh: $run has no checkpoint; skipped" >&2; continue; }
  name=$(echo "$run" | sed 's#/*$##' | awk -F/ '{print $(NF-2)"/"$(NF-1)"/"$NF}')
  for p in "${perturbs[@]}"; do
    for r in "${rules[@]}"; do
      if grep -qF "$name,$p,$r,$tag," "$out"; then continue; fi
      flags=(--run "$run" --episodes "$episodes" --path-rule "$r" "${extra[@]}")
      [ "$p" = none ] || flags+=(--perturb "$p")
      csv="$dir/episodes/$(echo "$name-$p-$r$(echo "$tag" | tr -d ' ')" | tr '/:' '__').csv"
      t0=$(date +%s.%N)
      line=$("$rmi" eval "${flags[@]}" --episodes-csv "$csv" 2>/dev/null | tail -1)
      t1=$(date +%s.%N)
      row=$(python3 -c 'import json,sys; d=json.loads(sys.argv[1]); print(",".join(str(d[k]) for k in ["episodes","success_rate","total_reward_mean","placement_error_mean_m","steps_mean"]))' "$line")
      wall=$(python3 -c "print(round($t1-$t0,1))")
      echo "$name,$p,$r,$tag,$row,$wall" | tee -a "$out"
    done
  done
done
