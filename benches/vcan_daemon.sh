#!/bin/sh
# The daemon on vcan: CPU and memory at a 100 Hz input rate, and the latency from an input
# frame to the FRICTION_ESTIMATE that first uses it, beside cangw's forwarding time, all
# measured in one run on one machine: the daemon on the fixed tick, then stepping on the
# yaw-rate message (`run --step-on yaw_rate`), then cangw. Needs vcan, can-gw and can-utils:
# run it through scripts/bench-vcan (which boots the VM where the kernel has no CAN), or as
# root natively.
set -eu
BIN=${BIN:-target/release/frictiond}
SECONDS_OF_DRIVE=${SECONDS_OF_DRIVE:-15}
# The modes take turns, ROUNDS times over, so that a change in the host's load (the VM shares
# it) falls on each of them alike; the summary gives each mode's median over its rounds.
ROUNDS=${ROUNDS:-3}
T=$(mktemp -d)
# Removed however the script ends, a failed step included (set -e).
trap 'rm -rf "$T"' EXIT
sh scripts/vcan-up
modprobe can-gw 2>/dev/null || true

# A drive at 100 Hz: VEHICLE_DYNAMICS, STEERING, WHEEL_SPEEDS every 10 ms, VEHICLE_SPEED 20 ms.
$BIN simulate --scenario sine --duration "$SECONDS_OF_DRIVE" --candump "$T/drive.log" 2>/dev/null

# One run of the daemon over the drive: measure LABEL ROUND BINARY [RUN ARGS]. Writes
# $T/LABEL.ROUND.capture (candump -L of the bus) and a line of $T/stats (CPU ticks, wall ns,
# RSS, CPU ns). The CPU is the scheduler's run time (/proc/PID/schedstat, in ns), not the
# ticks of /proc/PID/stat: those charge a whole 4 ms tick to whoever runs when it comes, and
# the daemon runs in bursts that timer interrupts start.
# With PIN=1 the daemon runs on CPU 1 and the player and candump on CPU 0 (see PINNED below).
measure() {
  label=$1; round=$2; bin=$3; shift 3
  on_daemon_cpu=""; on_bus_cpu=""
  if [ "${PIN:-}" = 1 ]; then on_daemon_cpu="taskset -c 1"; on_bus_cpu="taskset -c 0"; fi
  $on_daemon_cpu $bin run --config examples/frictiond.toml --interface vcan0 "$@" 2> "$T/$label.err" &
  PID=$!
  sleep 1
  $on_bus_cpu candump -L vcan0 > "$T/$label.capture" &
  DUMP=$!
  sleep 0.5
  ticks() { awk '{print $14 + $15}' "/proc/$PID/stat"; }
  run_ns() { cut -d' ' -f1 "/proc/$PID/schedstat"; }
  # Wake-ups: the times the daemon went to sleep waiting (for a frame or the tick).
  wakeups() { awk '/^voluntary_ctxt_switches/ {print $2}' "/proc/$PID/status"; }
  start_wakeups=$(wakeups)
  start_ticks=$(ticks)
  start_run=$(run_ns)
  start_ns=$(date +%s%N)
  $on_bus_cpu canplayer -I "$T/drive.log"
  end_ticks=$(ticks)
  end_run=$(run_ns)
  end_wakeups=$(wakeups)
  end_ns=$(date +%s%N)
  hwm=$(awk '/VmHWM/ {print $2}' "/proc/$PID/status")
  rss=$(awk '/VmRSS/ {print $2}' "/proc/$PID/status")
  kill -TERM $PID; wait $PID || true
  kill -TERM $DUMP; wait $DUMP || true
  mv "$T/$label.capture" "$T/$label.$round.capture"
  echo "$label $round $start_ticks $end_ticks $start_ns $end_ns $hwm $rss $start_run $end_run $((end_wakeups - start_wakeups))" >> "$T/stats"
}
# BEFORE=path/to/an/older/frictiond adds its fixed-tick run, for a before/after in one boot.
round=1
while [ "$round" -le "$ROUNDS" ]; do
  if [ -n "${BEFORE:-}" ]; then measure before "$round" "$BEFORE"; fi
  measure tick "$round" "$BIN"
  measure trigger "$round" "$BIN" --step-on yaw_rate
  # PINNED=1: the trigger mode again with the daemon alone on its CPU. Under emulation a
  # switch between processes (a CR3 write) flushes QEMU's whole software TLB, which the
  # daemon then refills at every wake-up when the player and candump share its CPU.
  if [ "${PINNED:-}" = 1 ]; then PIN=1 measure trigger-pinned "$round" "$BIN" --step-on yaw_rate; fi
  round=$((round + 1))
done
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

clocksource=$(cat /sys/devices/system/clocksource/clocksource0/current_clocksource)
/usr/bin/python3 - "$T" "$hz" "$replay_ms" "$clocksource" <<'PY'
import sys, statistics
t, hz, replay_ms, clocksource = sys.argv[1:]
print(f"clocksource: {clocksource}")
summary = {}
def frames(path):
    out = []
    for line in open(path):
        p = line.split()
        if len(p) >= 3:
            out.append((float(p[0].strip("()")), p[2].split("#")[0], p[2]))
    return out
q = lambda v, p: sorted(v)[int(p * (len(v) - 1))] * 1e6 if v else float("nan")
# The frames the daemon's kernel filter passes (every message examples/frictiond.toml maps).
received_ids = ("101", "102", "103", "104")
for line in open(f"{t}/stats"):
    label, rnd, t0, t1, n0, n1, hwm, rss, r0, r1, wakeups = line.split()
    mode = label
    label = f"{label} (round {rnd})"
    wall = (int(n1) - int(n0)) / 1e9
    cpu = (int(r1) - int(r0)) / 1e9
    ticks = (int(t1) - int(t0)) / int(hz)
    cap = frames(f"{t}/{line.split()[0]}.{rnd}.capture")
    received = [x for x in cap if x[1] in received_ids]
    inputs = [x for x in cap if x[1] in ("101", "102", "104")]
    # Only the outputs while the drive plays: before and after it the inputs are stale.
    first, last = inputs[0][0], inputs[-1][0]
    outputs = [x for x in cap if x[1] == "3A0" and first <= x[0] <= last]
    # Latency: each output frame against the newest input frame before it (the one its step
    # used, or newer); with the fixed tick an upper bound of the use of that input.
    lat, j = [], 0
    for (ts, _, _) in outputs:
        while j + 1 < len(inputs) and inputs[j + 1][0] <= ts:
            j += 1
        if inputs and inputs[j][0] <= ts:
            lat.append(ts - inputs[j][0])
    per_frame = 1e6 * cpu / len(received) if received else float("nan")
    print(f"{label}: {len(received)} frames received over {wall:.1f} s ({len(received)/wall:.0f}/s), {len(outputs)} FRICTION_ESTIMATE; {wakeups} wake-ups, {int(wakeups)/max(len(received),1):.2f} a frame")
    print(f"{label}: daemon CPU {cpu:.2f} s = {100*cpu/wall:.2f} % of a core (ticks: {ticks:.2f} s), {per_frame:.0f} us a frame received; RSS {int(rss)/1024:.1f} MiB, peak {int(hwm)/1024:.1f} MiB")
    print(f"{label}: newest input -> FRICTION_ESTIMATE: median {q(lat,0.5):.0f} us, p99 {q(lat,0.99):.0f} us over {len(lat)} output frames")
    summary.setdefault(mode, []).append((per_frame, q(lat, 0.5)))
for mode, rounds in summary.items():
    cpu = statistics.median(r[0] for r in rounds)
    lat = statistics.median(r[1] for r in rounds)
    print(f"{mode}: median of {len(rounds)} rounds: {cpu:.0f} us CPU a frame received, newest input -> FRICTION_ESTIMATE median {lat:.0f} us")
gin = {x[2]: x[0] for x in frames(f"{t}/gw_in.log")}
gw = [ts - gin[f] for (ts, _, f) in frames(f"{t}/gw_out.log") if f in gin]
print(f"cangw forwarding vcan0 -> vcan1: median {q(gw,0.5):.0f} us, p99 {q(gw,0.99):.0f} us over {len(gw)} frames")
print(f"offline replay of the RAV4 log here: {replay_ms} ms")
PY
