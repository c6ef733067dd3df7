#!/usr/bin/env python3
"""Two frictiond builds, the same estimates up to round-off: for a change that should only make
the estimator faster.

Simulates (with OLD_BINARY) the 2.5° ramp and a 10-minute normal drive, runs `estimate` of each
with both binaries, and compares the CSVs row by row: every `valid` must be the same and μ
within --mu-tolerance relative (default 1e-7); the worst relative difference of every other
column is printed. With --reproduce it also compares `frictiond reproduce` (a few minutes
each), line by line but its timing line. Exit status 1 on a difference.

Usage: python3 benches/estimate_same_outputs.py OLD_BINARY NEW_BINARY [--mu-tolerance 1e-7]
           [--reproduce]
"""
import argparse
import csv
import os
import subprocess
import sys
import tempfile

ap = argparse.ArgumentParser()
ap.add_argument("old")
ap.add_argument("new")
ap.add_argument("--mu-tolerance", type=float, default=1e-7)
ap.add_argument("--reproduce", action="store_true")
a = ap.parse_args()

work = tempfile.mkdtemp(prefix="estimate-same-")
same = True


def run(binary, *args):
    return subprocess.run([binary, *args], check=True, capture_output=True, text=True).stdout


for scenario in ["ramp", "normal-drive"]:
    drive = os.path.join(work, f"{scenario}.csv")
    run(a.old, "simulate", "--scenario", scenario, "--csv", drive)
    rows = {}
    for name, binary in (("old", a.old), ("new", a.new)):
        out = os.path.join(work, f"{scenario}-{name}.csv")
        run(binary, "estimate", drive, "--csv", out)
        with open(out) as f:
            rows[name] = list(csv.DictReader(f))
    old, new = rows["old"], rows["new"]
    if len(old) != len(new):
        print(f"{scenario}: {len(old)} rows against {len(new)}")
        same = False
        continue
    worst = {}
    valid_differ = 0
    for o, n in zip(old, new):
        valid_differ += o["valid"] != n["valid"]
        for column in o:
            if column in ("t", "valid"):
                continue
            x, y = float(o[column]), float(n[column])
            d = 0.0 if x == y else abs(x - y) / max(abs(x), 1e-9)
            if d > worst.get(column, (0.0, ""))[0]:
                worst[column] = (d, o["t"])
    ok = valid_differ == 0 and worst.get("mu", (0.0, ""))[0] <= a.mu_tolerance
    same &= ok
    print(
        f"{scenario}: {len(old)} rows, valid differs in {valid_differ}; worst relative: "
        + (", ".join(f"{c} {d:.1e} (t {t})" for c, (d, t) in worst.items()) or "none")
        + ("" if ok else "  DIFFERENT")
    )

if a.reproduce:
    printed = [run(b, "reproduce").splitlines() for b in (a.old, a.new)]
    timing = "compute time per step"
    differ = [
        (o, n)
        for o, n in zip(*printed)
        if o != n and not (o.startswith(timing) and n.startswith(timing))
    ]
    if differ or len(printed[0]) != len(printed[1]):
        same = False
        for o, n in differ[:10]:
            print(f"reproduce:\n  - {o}\n  + {n}")
    print(f"reproduce: {len(differ)} lines differ but the timing line")

print("same" if same else "DIFFERENT")
sys.exit(0 if same else 1)
