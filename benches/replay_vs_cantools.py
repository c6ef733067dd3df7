#!/usr/bin/env python3
"""Replay throughput: frictiond against a cantools script on the same log, side by side.

Runs, alternating, N times each:
  - cantools: read the candump log with cantools' logreader and decode every frame whose ID
    the DBC knows (what `cantools decode` does);
  - frictiond decode: the same job with frictiond's codec (all signals of every known frame);
  - frictiond replay: the whole gateway pipeline (decode the mapped inputs, run the estimator
    at 100 Hz, encode the output frames).
Prints the median wall time of each and the ratios.

Usage: python3 benches/replay_vs_cantools.py [LOG] [DBC] [CONFIG] [N]
(defaults: the RAV4 log and DBC of ../shared/data, examples/toyota-rav4.toml, 5)
"""
import statistics
import subprocess
import sys
import time

import cantools
from cantools import logreader

log = sys.argv[1] if len(sys.argv) > 1 else "../shared/data/logs/comma2k19_rav4_seg40.log"
dbc = sys.argv[2] if len(sys.argv) > 2 else "../shared/data/dbc/toyota_new_mc_pt_generated.dbc"
config = sys.argv[3] if len(sys.argv) > 3 else "examples/toyota-rav4.toml"
n = int(sys.argv[4]) if len(sys.argv) > 4 else 5
binary = "target/release/frictiond"


def cantools_decode():
    db = cantools.database.load_file(dbc, strict=False)
    known = {m.frame_id: m for m in db.messages}
    decoded = 0
    with open(log) as f:
        for frame in logreader.Parser(f):
            m = known.get(frame.frame_id)
            if m is not None and len(frame.data) == m.length:
                m.decode(frame.data, decode_choices=False)
                decoded += 1
    return decoded


def timed(fn):
    t = time.perf_counter()
    fn()
    return time.perf_counter() - t


def run(args):
    subprocess.run(args, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)


results = {"cantools decode": [], "frictiond decode": [], "frictiond replay": []}
for _ in range(n):
    results["cantools decode"].append(timed(cantools_decode))
    results["frictiond decode"].append(timed(lambda: run([binary, "decode", "--dbc", dbc, log])))
    results["frictiond replay"].append(
        timed(lambda: run([binary, "replay", log, "--config", config])))

frames = sum(1 for line in open(log) if line.startswith("("))
med = {k: statistics.median(v) for k, v in results.items()}
for k, v in med.items():
    print(f"{k:18} median {v * 1000:8.1f} ms  ({frames / v / 1e6:.2f} M lines/s) over {n} runs")
print(f"frictiond decode is {med['cantools decode'] / med['frictiond decode']:.0f}x faster than cantools")
print(f"frictiond replay is {med['cantools decode'] / med['frictiond replay']:.0f}x faster than cantools decode")
