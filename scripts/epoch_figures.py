#!/usr/bin/env python3
"""Prints a train run's seconds per epoch and CPU share: `epoch_figures.py RUN_DIR`.

Seconds per epoch over epochs 2 … N (the first epoch's random-action fill left out), from
metrics.jsonl's wall clock; CPU share = CPU time / (wall × threads) over the same epochs, from
timings.csv ("n/a" for builds before timings.csv had the CPU clock). Used by
scripts/epoch-vs-commit.sh and scripts/sweep-throughput.sh.
"""
import csv
import json
import os
import sys

run = sys.argv[1]
wall = {}
for line in open(os.path.join(run, "metrics.jsonl")):
    r = json.loads(line)
    wall[r["epoch"]] = r["wall_s"]
e = sorted(wall)
per_epoch = (wall[e[-1]] - wall[e[0]]) / (len(e) - 1)
share = "n/a"
path = os.path.join(run, "timings.csv")
if os.path.exists(path):
    cpu = avail = 0.0
    for row in csv.reader(open(path)):
        if len(row) == 5 and row[1] == "epoch" and row[0] != "epoch" and int(row[0]) > 1:
            cpu += float(row[3])
            avail += float(row[2]) * int(row[4])
    if avail > 0:
        share = f"{cpu / avail:.2f}"
print(f"{per_epoch:.2f} {share}")
