#!/usr/bin/env python3
"""Two frictiond builds, the same replay outputs: the estimates CSV, the output frames, the
summary (every count, and every rejected line with its reason) and what is printed.

Replays, with each binary: the RAV4 log (--loop 2), and a copy of its first 20,000 lines with
5 % of them mangled (seeded): doubled spaces, tabs, `R`/`T`/other suffixes, trailing blanks,
CRLF, `##`, a non-ASCII interface, lower-case hex, short or odd data, bad hex digits, cut
lines, 8-digit IDs, time going backwards, comments and blank lines. Compares the files byte
for byte (the summary's resident-memory figures left out). The summary names only the first
five rejected lines, so each 10-line piece of the mangled log with a mangled line in it is
also replayed on its own, and its summary compared: every rejected line, with its reason.
Exit status 1 on a difference.

Usage: python3 benches/replay_same_outputs.py OLD_BINARY NEW_BINARY [--log LOG]
           [--config CONFIG]
"""
import argparse
import json
import os
import random
import subprocess
import sys
import tempfile

ap = argparse.ArgumentParser()
ap.add_argument("old")
ap.add_argument("new")
ap.add_argument("--log", default="../shared/data/logs/comma2k19_rav4_seg40.log")
ap.add_argument("--config", default="examples/toyota-rav4.toml")
a = ap.parse_args()

work = tempfile.mkdtemp(prefix="replay-same-")


def mangle(line, rng):
    """One line made unusual, or wrong, in one of many ways."""
    t, iface, frame = line.split(" ")
    ident, _, data = frame.partition("#")
    choice = rng.randrange(22)
    return [
        lambda: f"{t}  {iface} {frame}",
        lambda: f"{t}\t{iface} {frame}",
        lambda: f"{t} {iface} {frame} R",
        lambda: f"{t} {iface} {frame} T",
        lambda: f"{t} {iface} {frame} X",
        lambda: f"{t} {iface} {frame}  ",
        lambda: f"{t} {iface} {frame}\r",
        lambda: f"{t} {iface} {ident}##{data}",
        lambda: f"{t} cän0 {frame}",
        lambda: f"{t} {iface} {ident}#{data.lower()}",
        lambda: f"{t} {iface} {ident}#{data[:6]}",
        lambda: f"{t} {iface} {ident}#{data[:7]}",
        lambda: f"{t} {iface} {ident}#{data[:5]}G{data[6:]}",
        lambda: line[: rng.randrange(1, len(line))],
        lambda: f"{t} {iface} 00000{ident}#{data}",
        lambda: f"(0000046000.000000) {iface} {frame}",
        lambda: "# a comment",
        lambda: "",
        lambda: f"{t} {iface} {ident}#{data}{data}",
        lambda: f"{t} {iface}{frame}",
        lambda: f"{t} {iface} {ident}#{data[:8]}.{data[8:]}",
        lambda: f"{t} {iface}_long_name {frame}",
    ][choice]()


rng = random.Random(12)
mangled = os.path.join(work, "mangled.log")
pieces = {}
with open(a.log) as f, open(mangled, "w", newline="") as out:
    for i, line in enumerate(f):
        if i == 20_000:
            break
        line = line.rstrip("\n")
        changed = rng.random() < 0.05
        line = mangle(line, rng) if changed else line
        out.write(line + "\n")
        pieces.setdefault(i // 10, [False, []])
        pieces[i // 10][0] |= changed
        pieces[i // 10][1].append(line)


def outputs(binary, log, name, loops):
    d = os.path.join(work, name)
    os.makedirs(d)
    p = subprocess.run(
        [binary, "replay", log, "--config", a.config, "--loop", str(loops), "--json",
         "--csv", os.path.join(d, "estimates.csv"),
         "--candump-out", os.path.join(d, "friction.log")],
        capture_output=True, check=True)
    summary = json.loads(p.stdout)
    summary.pop("rss_kib", None)
    summary = {k: v for k, v in summary.items() if "rss" not in k}
    files = {"summary": json.dumps(summary, indent=1, sort_keys=True).encode(),
             "stderr": p.stderr}
    for f in ("estimates.csv", "friction.log"):
        with open(os.path.join(d, f), "rb") as fh:
            files[f] = fh.read()
    return files, summary


same = True
for log, loops in [(a.log, 2), (mangled, 1)]:
    old, summary = outputs(a.old, log, f"old-{os.path.basename(log)}", loops)
    new, _ = outputs(a.new, log, f"new-{os.path.basename(log)}", loops)
    counts = summary.get("counts", {})
    print(f"{log} x{loops}: lines {counts.get('lines')}, decoded {counts.get('decoded')}, "
          f"ignored {counts.get('ignored')}, rejected {counts.get('rejected')}, "
          f"steps {summary.get('steps')}")
    for k in old:
        ok = old[k] == new[k]
        same &= ok
        print(f"  {k:14} {len(old[k]):9} bytes: {'the same' if ok else 'DIFFERENT'}")


def summary_of(binary, log):
    p = subprocess.run([binary, "replay", log, "--config", a.config, "--json"],
                       capture_output=True, check=True)
    summary = json.loads(p.stdout)
    return {k: v for k, v in summary.items() if "rss" not in k}, p.stderr


rejected = differ = most = 0
for n, (changed, lines) in pieces.items():
    if not changed:
        continue
    piece = os.path.join(work, f"piece-{n}.log")
    with open(piece, "w", newline="") as out:
        out.write("".join(line + "\n" for line in lines))
    old, new = summary_of(a.old, piece), summary_of(a.new, piece)
    rejected += old[0]["counts"]["rejected"]
    most = max(most, old[0]["counts"]["rejected"])
    if old != new:
        differ += 1
        print(f"  {piece}: DIFFERENT summaries")
    os.remove(piece)
same &= differ == 0
print(f"{sum(c for c, _ in pieces.values())} pieces of 10 lines with a mangled line, "
      f"{rejected} rejected lines in them (at most {most} a piece; the summary names 5): "
      f"{differ} pieces differ")
print("outputs the same" if same else "outputs DIFFER", f"(files in {work})")
sys.exit(0 if same else 1)
