#!/usr/bin/env python3
"""Many logs on all cores: `frictiond replay LOG… --jobs N` for N = 1 and N = the cores.

Copies the RAV4 drive into COPIES logs in a temporary directory and replays them all, with
--loop LOOPS and a CSV beside each log, alternating the job counts, RUNS times each. Prints
the median wall time, CPU time (user + system) and peak resident memory (from /usr/bin/time)
of each, the speed-up over one job, and the load average before and after: on a shared
machine the CPU time shows whether the work grew with the jobs when the wall time cannot
show the speed-up.

Usage: python3 benches/replay_jobs.py [--copies 8] [--loops 5] [--runs 5] [--jobs 1,2]
           [--log LOG] [--config CONFIG] [--binary target/release/frictiond]
"""
import argparse
import os
import shutil
import statistics
import subprocess
import tempfile
import time

ap = argparse.ArgumentParser()
ap.add_argument("--log", default="../shared/data/logs/comma2k19_rav4_seg40.log")
ap.add_argument("--config", default="examples/toyota-rav4.toml")
ap.add_argument("--copies", type=int, default=8)
ap.add_argument("--loops", type=int, default=5)
ap.add_argument("--runs", type=int, default=5)
ap.add_argument("--jobs", default=f"1,{os.cpu_count()}")
ap.add_argument("--binary", default="target/release/frictiond")
a = ap.parse_args()

tmp = tempfile.mkdtemp(prefix="replay-jobs-")
logs = []
for i in range(a.copies):
    logs.append(os.path.join(tmp, f"drive{i}.log"))
    shutil.copy(a.log, logs[-1])
job_counts = [int(j) for j in a.jobs.split(",")]


def run(jobs):
    """Wall seconds, peak RSS (KiB) and CPU seconds of one replay of all the logs."""
    args = ["/usr/bin/time", "-f", "%M %U %S", a.binary, "replay", *logs, "--config", a.config,
            "--loop", str(a.loops), "--csv", "--jobs", str(jobs)]
    t = time.perf_counter()
    p = subprocess.run(args, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                       text=True)
    rss, user, system = p.stderr.strip().splitlines()[-1].split()
    return time.perf_counter() - t, int(rss), float(user) + float(system)


load_before = os.getloadavg()[0]
times = {j: [] for j in job_counts}
rss = {j: [] for j in job_counts}
cpu = {j: [] for j in job_counts}
for _ in range(a.runs):
    for j in job_counts:
        t, m, c = run(j)
        times[j].append(t)
        rss[j].append(m)
        cpu[j].append(c)
shutil.rmtree(tmp)

lines = a.copies * a.loops * sum(1 for _ in open(a.log, "rb"))
print(f"{a.copies} logs x{a.loops} loops ({lines} lines), CSV beside each; {os.cpu_count()} "
      f"cores, load average before/after {load_before:.2f}/{os.getloadavg()[0]:.2f}")
one = statistics.median(times[job_counts[0]])
for j in job_counts:
    med = statistics.median(times[j])
    print(f"--jobs {j}: median {med * 1000:7.0f} ms (range {min(times[j]) * 1000:.0f}-"
          f"{max(times[j]) * 1000:.0f}), {lines / med / 1e6:5.2f} M lines/s, "
          f"CPU {statistics.median(cpu[j]) * 1000:.0f} ms, peak RSS {max(rss[j])} KiB, "
          f"{one / med:.2f}x --jobs {job_counts[0]}")
