#!/usr/bin/env bash
# Inference on recordings converted to other tools' formats, for the table in
# docs/robustness.md ("Recordings from other tools").
#
#   bash scripts/foreign_recordings.sh [TASK...]   (default: the five built-in tasks)
#
# For each task: records the demonstration set with `rmi demos` (defaults), then
#  - downscales the front frames (ffmpeg, area filter) to each size in SIZES and infers
#    from the PNG folders with the table crop scaled to that size and on whole frames;
#  - infers on whole frames downscaled to each size in GRID_SIZES with --grid 8 and 4;
#  - transcodes each demonstration to H.264 mp4 at each CRF in CRFS and infers with the
#    table crop and on whole frames;
# and prints one line per run: the settings and `rmi compare`'s verdict against the task's
# ground truth. RMI (default target/release/rmi, built if missing) is the binary; OUT
# (default a temporary folder) keeps the recordings.
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
# shellcheck disable=SC1091
source "${RMI_CACHE:-$HOME/.cache/rmi}/env.sh"
RMI="${RMI:-target/release/rmi}"
[ -x "$RMI" ] || cargo build --release --locked
OUT="${OUT:-$(mktemp -d)}"
SIZES="${SIZES:-256 84 64 48 32 24 16}"
GRID_SIZES="${GRID_SIZES:-12 8 6 4}"
CRFS="${CRFS:-23 35 45}"
TASKS=("$@")
[ "${#TASKS[@]}" -gt 0 ] || TASKS=(stack2 place2 pyramid3 stack3 place3)

# The table crop rmi infer chooses for 256x256 frames, scaled to S pixels: x,y,w,h.
crop_for() {
  local s=$1 x0 y0 x1 y1
  x0=$((CX * s / 256)); y0=$((CY * s / 256))
  x1=$(((CX + CW) * s / 256 + ((CX + CW) * s % 256 > 0)))
  y1=$(((CY + CH) * s / 256 + ((CY + CH) * s % 256 > 0)))
  echo "$x0,$y0,$((x1 - x0)),$((y1 - y0))"
}

# verdict TASK RECORDING ARGS...: infers and prints the states and the verdict.
verdict() {
  local task=$1 rec=$2; shift 2
  local rm="$OUT/rm-$$"
  rm -rf "$rm"
  local report
  if report=$("$RMI" infer --demos "$rec" --out "$rm" "$@" 2>&1); then
    echo "$(echo "$report" | head -1 | cut -d, -f1) | $("$RMI" compare --rm "$rm/rm.json" --demos "$OUT/$task" | tail -1)"
  else
    echo "refused: $(echo "$report" | head -1 | cut -c1-120)"
  fi
  rm -rf "$rm"
}

for task in "${TASKS[@]}"; do
  demos="$OUT/$task"
  [ -d "$demos" ] || "$RMI" demos --task "$task" --out "$demos" > /dev/null
  "$RMI" infer --demos "$demos" --out "$OUT/ref-$task" > /dev/null
  read -r CX CY CW CH < <("$RMI_PYTHON" -c 'import json,sys; c=json.load(open(sys.argv[1]))["crop"]; print(c["x"], c["y"], c["width"], c["height"])' "$OUT/ref-$task/inference.json")
  for s in $SIZES; do
    small="$OUT/$task-$s"
    rm -rf "$small"
    for d in "$demos"/demo_*; do
      mkdir -p "$small/$(basename "$d")"
      ffmpeg -nostdin -v error -i "$d/front/%06d.png" -vf "scale=$s:$s:flags=area" "$small/$(basename "$d")/%06d.png"
    done
    echo "$task ${s}x$s table crop $(crop_for "$s"): $(verdict "$task" "$small" --crop "$(crop_for "$s")")"
    echo "$task ${s}x$s whole frames: $(verdict "$task" "$small")"
    rm -rf "$small"
  done
  for g in 8 4; do
    for s in $GRID_SIZES; do
      small="$OUT/$task-$s"
      rm -rf "$small"
      for d in "$demos"/demo_*; do
        mkdir -p "$small/$(basename "$d")"
        ffmpeg -nostdin -v error -i "$d/front/%06d.png" -vf "scale=$s:$s:flags=area" "$small/$(basename "$d")/%06d.png"
      done
      echo "$task ${s}x$s whole frames --grid $g: $(verdict "$task" "$small" --grid "$g")"
      rm -rf "$small"
    done
  done
  for crf in $CRFS; do
    v="$OUT/$task-crf$crf"
    rm -rf "$v"; mkdir -p "$v"
    for d in "$demos"/demo_*; do
      ffmpeg -nostdin -v error -framerate 10 -i "$d/front/%06d.png" -c:v libx264 -crf "$crf" -pix_fmt yuv420p "$v/$(basename "$d").mp4"
    done
    echo "$task H.264 crf $crf ($(du -sb "$v" | cut -f1) bytes) table crop: $(verdict "$task" "$v" --crop "$CX,$CY,$CW,$CH")"
    echo "$task H.264 crf $crf whole frames: $(verdict "$task" "$v")"
    rm -rf "$v"
  done
done
