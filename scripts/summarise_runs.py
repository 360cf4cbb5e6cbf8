#!/usr/bin/env python3
"""Markdown table of DQRM runs: for each run folder (eval.csv, train.csv, done = wall seconds
written by scripts/learning_runs.sh), the episodes, the mean total reward and placement error
of the last 3 greedy evaluations, the first evaluation at total reward >= 0.9, wall time, and
training episodes per hour (3600 / the median of train.csv's episode_s: acting, stepping,
labeling and the K updates of one episode; pre-training and evaluations excluded).
    scripts/summarise_runs.py RUN_DIR...
"""
import csv
import os
import sys


def row(run):
    with open(os.path.join(run, "eval.csv")) as f:
        evals = list(csv.DictReader(f))
    with open(os.path.join(run, "train.csv")) as f:
        train = list(csv.DictReader(f))
    episodes = len(train)
    secs = sorted(float(t["episode_s"]) for t in train)
    per_hour = f"{3600 / secs[len(secs) // 2]:.0f}" if secs else "-"
    last = evals[-3:]
    mean = lambda k: sum(float(e[k]) for e in last) / len(last) if last else float("nan")
    first = next((e["episode"] for e in evals if float(e["total_reward"]) >= 0.9), "-")
    wall = "-"
    done = os.path.join(run, "done")
    if os.path.exists(done):
        wall = f"{int(open(done).read().strip()) / 60:.1f} min"
    name = os.path.join(os.path.basename(os.path.dirname(run.rstrip("/"))), os.path.basename(run.rstrip("/")))
    return f"| {name} | {episodes} | {mean('total_reward'):.3f} | {mean('placement_error') * 1000:.1f} mm | {first} | {wall} | {per_hour} |"


print("| run | episodes | last 3 evaluations: total reward | last 3: placement error | first evaluation >= 0.9 | wall time | episodes/hour |")
print("|---|---|---|---|---|---|---|")
for r in sys.argv[1:]:
    print(row(r))
