#!/bin/sh
# The daemon on vcan: CPU and memory at a 100 Hz input rate, and the latency from an input
# frame to the FRICTION_ESTIMATE that first uses it, beside cangw's forwarding time, all
# measured in one run on one machine. Needs vcan, can-gw and can-utils: run it through
# scripts/bench-vcan (which boots the VM where the kernel has no CAN), or as root natively.
set -eu
BIN=${BIN:-target/release/frictiond}
SECONDS_OF_DRIVE=${SECONDS_OF_DRIVE:-30}
T=$(mktemp -d)
# Removed however the script ends, a failed step included (set -e).
trap 'rm -rf "$T"' EXIT
sh scripts/vcan-up
modprobe can-gw 2>/dev/null || true

# A drive at 100 Hz: VEHICLE_DYNAMICS, STEERING, WHEEL_SPEEDS every 10 ms, VEHICLE_SPEED 20 ms.
$BIN simulate --scenario sine --duration "$SECONDS_OF_DRIVE" --candump "$T/drive.log" 2>/dev/null

$BIN run --config examples/frictiond.toml --interface vcan0 2> "$T/daemon.err" &
PID=$!
sleep 1
candump -L vcan0 > "$T/capture.log" &
DUMP=$!
sleep 0.5
ticks() { awk '{print $14 + $15}' "/proc/$PID/stat"; }
start_ticks=$(ticks)
start_ns=$(date +%s%N)
canplayer -I "$T/drive.log"
end_ticks=$(ticks)
end_ns=$(date +%s%N)
hwm=$(awk '/VmHWM/ {print $2}' "/proc/$PID/status")
rss=$(awk '/VmRSS/ {print $2}' "/proc/$PID/status")
kill -TERM $PID; wait $PID || true
kill -TERM $DUMP; wait $DUMP || true
hz=$(getconf CLK_TCK)

# cangw forwarding of the same traffic, vcan0 -> vcan1, timed by candump on both.
cangw -F 2>/dev/null || true
cangw -A -s vcan0 -d vcan1 -e -f 101:7FF
candump -L vcan0,101:7FF > "$T/gw_in.log" &
D0=$!
candump -L vcan1,101:7FF > "$T/gw_out.log" &
D1=$!
sleep 0.5
head -n 2000 "$T/drive.log" | canplayer
sleep 0.5
kill -TERM $D0 $D1; wait $D0 $D1 || true
cangw -F

# Offline replay speed inside this machine, to compare with the same command on the host.
replay_start=$(date +%s%N)
$BIN replay ../shared/data/logs/comma2k19_rav4_seg40.log --config examples/toyota-rav4.toml 2>/dev/null
replay_ms=$(( ($(date +%s%N) - replay_start) / 1000000 ))

/usr/bin/python3 - "$T" "$start_ticks" "$end_ticks" "$start_ns" "$end_ns" "$hz" "$hwm" "$rss" "$replay_ms" <<'PY'
import statistics, sys
t, t0, t1, n0, n1, hz, hwm, rss, replay_ms = sys.argv[1:]
wall = (int(n1) - int(n0)) / 1e9
cpu = (int(t1) - int(t0)) / int(hz)
def frames(path):
    out = []
    for line in open(path):
        p = line.split()
        if len(p) >= 3:
            out.append((float(p[0].strip("()")), p[2].split("#")[0], p[2]))
    return out
cap = frames(f"{t}/capture.log")
inputs = [x for x in cap if x[1] in ("101", "102", "104")]
outputs = [x for x in cap if x[1] == "3A0"]
# Latency: each output frame against the newest input frame before it (the one its step used,
# or newer). Every output is periodic, so this is an upper bound of the use of that input.
lat, j = [], 0
for (ts, _, _) in outputs:
    while j + 1 < len(inputs) and inputs[j + 1][0] <= ts:
        j += 1
    if inputs and inputs[j][0] <= ts:
        lat.append(ts - inputs[j][0])
gin = {x[2]: x[0] for x in frames(f"{t}/gw_in.log")}
gw = [ts - gin[f] for (ts, _, f) in frames(f"{t}/gw_out.log") if f in gin]
q = lambda v, p: sorted(v)[int(p * (len(v) - 1))] * 1e6 if v else float("nan")
print(f"input frames during the run: {len(inputs)} over {wall:.1f} s ({len(inputs)/wall:.0f} frames/s)")
print(f"daemon CPU: {cpu:.2f} s over {wall:.1f} s = {100*cpu/wall:.2f} % of a core; RSS {int(rss)/1024:.1f} MiB, peak {int(hwm)/1024:.1f} MiB")
print(f"input -> FRICTION_ESTIMATE latency: median {q(lat,0.5):.0f} us, p99 {q(lat,0.99):.0f} us over {len(lat)} output frames")
print(f"cangw forwarding vcan0 -> vcan1:    median {q(gw,0.5):.0f} us, p99 {q(gw,0.99):.0f} us over {len(gw)} frames")
print(f"offline replay of the RAV4 log here: {replay_ms} ms")
PY
