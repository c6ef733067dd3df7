#!/usr/bin/env python3
"""Replay throughput: frictiond against a cantools script doing the same work, and wc -l.

Plays a candump log LOOPS times over (the RAV4 drive, 20 times: 1,976,000 lines) and runs,
alternating, N times each:
  - wc -l: reads the same bytes and counts lines; the floor for anything that reads the log;
  - cantools, same work: each line split into its fields; frames of the config's interface
    whose ID is one of the config's input messages are decoded by cantools, every other ID
    skipped by its text before the data is read (cantools' own logreader, a regex and a
    datetime a line, is about 8x slower than this and would flatter frictiond);
  - frictiond replay: `frictiond replay LOG --config CONFIG --loop LOOPS` (no CSV), which
    parses every line, decodes the input signals, runs the estimator at 100 Hz and encodes
    the output frames;
  - frictiond replay with --csv (the same, writing a row per estimator step);
  - optionally --baseline BINARY: another frictiond build, the same replay (before/after).
The cantools work is timed inside this interpreter (the DBC load included, Python's start
not); the others as processes, from start to exit. Prints medians, lines/s and ratios, of
the wall time and of the CPU time (user + system, from getrusage): on a shared machine the
wall time includes waiting for a core, the CPU time does not.

Usage: python3 benches/replay_vs_cantools.py [--log LOG] [--config CONFIG] [--loops 20]
           [--runs 5] [--binary target/release/frictiond] [--baseline OTHER_BINARY]
(defaults: the RAV4 log of ../shared/data, examples/toyota-rav4.toml)
"""
import argparse
import os
import resource
import statistics
import subprocess
import tempfile
import time
import tomllib

import cantools

ap = argparse.ArgumentParser()
ap.add_argument("--log", default="../shared/data/logs/comma2k19_rav4_seg40.log")
ap.add_argument("--config", default="examples/toyota-rav4.toml")
ap.add_argument("--loops", type=int, default=20)
ap.add_argument("--runs", type=int, default=5)
ap.add_argument("--binary", default="target/release/frictiond")
ap.add_argument("--baseline", help="another frictiond binary to time beside --binary")
a = ap.parse_args()

with open(a.config, "rb") as f:
    config = tomllib.load(f)
dbc = os.path.join(os.path.dirname(a.config), config["can"]["dbc"])
interface = config["can"]["interface"]
input_messages = sorted({i["message"] for i in config["inputs"].values()})


def cantools_same_work():
    db = cantools.database.load_file(dbc, strict=False)
    inputs = {f"{m.frame_id:03X}": m for m in map(db.get_message_by_name, input_messages)}
    decoded = 0
    for _ in range(a.loops):
        with open(a.log) as f:
            for line in f:
                # (TIME) IFACE ID#DATA: the ID looked up before the data is touched.
                fields = line.split()
                if len(fields) < 3 or fields[1] != interface:
                    continue
                frame_id, _, data = fields[2].partition("#")
                m = inputs.get(frame_id)
                if m is None or len(data) != 2 * m.length:
                    continue
                m.decode(bytes.fromhex(data), decode_choices=False)
                decoded += 1
    return decoded


def cpu_seconds():
    """CPU time (user + system) of this interpreter and its finished children."""
    own, children = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(
        resource.RUSAGE_CHILDREN)
    return sum(r.ru_utime + r.ru_stime for r in (own, children))


def timed(fn):
    """Wall and CPU seconds of fn."""
    t, c = time.perf_counter(), cpu_seconds()
    fn()
    return time.perf_counter() - t, cpu_seconds() - c


def run(args):
    subprocess.run(args, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)


def replay(binary, *extra):
    return lambda: run([binary, "replay", a.log, "--config", a.config, "--loop", str(a.loops),
                        *extra])


csv = os.path.join(tempfile.mkdtemp(prefix="replay-bench-"), "estimates.csv")
jobs = {
    "wc -l": lambda: run(["wc", "-l"] + [a.log] * a.loops),
    f"cantools ({len(input_messages)} messages)": cantools_same_work,
    "frictiond replay": replay(a.binary),
    "frictiond replay --csv": replay(a.binary, "--csv", csv),
}
if a.baseline:
    jobs["baseline replay"] = replay(a.baseline)
results = {k: [] for k in jobs}
cpu = {k: [] for k in jobs}
load_before = os.getloadavg()[0]
for _ in range(a.runs):
    for k, fn in jobs.items():
        wall, used = timed(fn)
        results[k].append(wall)
        cpu[k].append(used)

lines = a.loops * sum(1 for _ in open(a.log, "rb"))
print(f"{a.log} x{a.loops}: {lines} lines; inputs {', '.join(input_messages)} on {interface}; "
      f"load average before/after: {load_before:.2f}/{os.getloadavg()[0]:.2f} on {os.cpu_count()} cores")
med = {k: statistics.median(v) for k, v in results.items()}
med_cpu = {k: statistics.median(v) for k, v in cpu.items()}
for k, v in med.items():
    spread = f"{min(results[k]) * 1000:.0f}-{max(results[k]) * 1000:.0f}"
    print(f"{k:26} median {v * 1000:8.1f} ms (range {spread}) {lines / v / 1e6:7.2f} M lines/s; "
          f"CPU {med_cpu[k] * 1000:8.1f} ms {lines / med_cpu[k] / 1e6:7.2f} M lines/s")
peer = next(k for k in med if k.startswith("cantools"))
for k in med:
    if k.startswith(("frictiond", "baseline")):
        print(f"{k:26} {med[peer] / med[k]:6.1f}x faster than cantools, "
              f"{med[k] / med['wc -l']:5.1f}x the time of wc -l "
              f"(CPU: {med_cpu[peer] / med_cpu[k]:.1f}x, {med_cpu[k] / med_cpu['wc -l']:.1f}x)")
