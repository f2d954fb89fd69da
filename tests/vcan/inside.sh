#!/usr/bin/env bash
# Runs inside the VM (or directly on a host with vcan): sets up the interfaces, records the
# candump-checked ones, runs every vcan test as a process of its own with a deadline, JOBS
# at a time (each test has its own interface), then the bus-load replay, which needs vcan.
# The checks of the captures that need only the files run afterwards (run.sh, check.sh).
#
# Progress, for whoever watches from outside (run.sh reads it if the VM's limit hits):
#   $out/plan.tsv      every test to run: binary, name
#   $out/results.tsv   one line per finished test: name, ok|FAILED|TIMEOUT, seconds
#   $out/running/NAME  one file per running test (its mtime, set by the host, is the start)
#   $out/tests/NAME.log its output
# Usage: inside.sh OUT_DIR PYTHON
# Environment: QUARTET_VCAN_JOBS (default 2), QUARTET_VCAN_TEST_TIMEOUT_S (default 420),
#              QUARTET_VCAN_ONLY (a regex: run only the tests whose names match).
set -uo pipefail
out=$1
py=$2
root=$(cd "$(dirname "$0")/../.." && pwd)
jobs=${QUARTET_VCAN_JOBS:-2}
deadline=${QUARTET_VCAN_TEST_TIMEOUT_S:-420}
only=${QUARTET_VCAN_ONLY:-}
export PYTHONDONTWRITEBYTECODE=1 QUARTET_VCAN_OUT="$out" QUARTET_PY="$py"
modprobe vcan 2>/dev/null || true
modprobe can-bcm 2>/dev/null || true # the kernel's SYNC (loaded on first use anyway)
# vcan0: SocketCAN round trip (candump-checked), later the bus-load replay; vcan1: down on
# purpose; vcan2: timeouts; vcan3: filters and the plantsim process; vcan4, vcan12, vcan13:
# the HIL runs (candump-checked against their MCAP files); vcan5..vcan11: fault drills and
# the third-party drive; vcan14, vcan16, vcan17: the HIL runs on CiA 402 drives; vcan15:
# python canopen as their master; vcan18..vcan23: the fault drills on CiA 402 drives;
# vcan24, vcan25: python canopen's LocalNodes as the drives, their power stages; vcan26: a
# reader flooded past its socket's receive queue; vcan27: the kernel's cyclic SYNC; vcan28,
# vcan29: the SYNC measured from the loop and from the kernel; vcan30..vcan35: the fault
# drills on CiA 402 drives with the kernel's SYNC; vcan36, vcan37: LocalNodes that fail the
# start-up, their power stages.
# One `ip` for all of them: a process each is slow on the emulated CPU.
existing=" $(ip -o link show type vcan 2>/dev/null | sed -n 's/^[0-9]*: \(vcan[0-9]*\)[:@].*/\1/p' | tr '\n' ' ') "
for i in $(seq 0 37); do
  [[ "$existing" == *" vcan$i "* ]] || echo "link add dev vcan$i type vcan"
  if [ $i = 1 ]; then echo "link set down vcan1"; else echo "link set up vcan$i"; fi
done | ip -batch - || exit 1

# Big receive buffers: on the emulated CPU candump falls behind the bus now and then.
sysctl -qw net.core.rmem_max=33554432 2>/dev/null || true
dumps=()
capture() { # capture IFACE FILE
  candump -L -r 16777216 "$1" > "$out/$2" &
  dumps+=($!)
}
capture vcan0 candump.log
capture vcan4 candump-hil-psd-projection.log
capture vcan12 candump-hil-gpc.log
capture vcan13 candump-hil-gpc-incremental.log
capture vcan14 candump-hil-cia402-gpc.log
sleep 0.5

# The plan: every test of every binary, the slowest first (so that two slots finish
# together), each test once.
all=$(cat "$out/tests.tsv") # listed by run.sh outside the VM
echo "== vcan: $(printf '%s\n' "$all" | grep -c .) tests listed at ${SECONDS} s in the VM"
# (By their times in a CI run, longest first: two slots then end within a few seconds.)
slowest_first='the_kernels_sync kernel_sync injected python_canopen_local_nodes_that_fail killing_the_daemon_trips_every_watchdog third_party gpc_constrained python_canopen_local_nodes_are closed_loop_across_processes_gpc_incremental closed_loop_across_processes_cia402_gpc_incremental python_canopen_masters tpdo_loss closed_loop_across_processes_cia402_gpc closed_loop_across_processes_gpc bus_silence drive_fault closed_loop cia402_ killing wall_clock'
: > "$out/plan.tsv"
# In bash alone: a process per test and pattern (cut, grep) is slow on the emulated CPU.
declare -A planned=()
for pat in $slowest_first ''; do
  while IFS=$'\t' read -r bin name; do
    [ -n "$name" ] && [ -z "${planned[$name]:-}" ] || continue
    [[ -z "$pat" || "$name" == *"$pat"* ]] || continue
    [[ -z "$only" || "$name" =~ $only ]] || continue
    planned[$name]=1
    printf '%s\t%s\n' "$bin" "$name" >> "$out/plan.tsv"
  done <<< "$all"
done
: > "$out/results.tsv"
mkdir -p "$out/running" "$out/tests"
echo "== vcan: $(wc -l < "$out/plan.tsv") tests, $jobs at a time, each within $deadline s (planned at ${SECONDS} s in the VM)"

run_test() { # run_test BINARY NAME
  local bin=$1 name=$2 t0 r status
  t0=$(date +%s)
  echo "$t0" > "$out/running/$name"
  echo "-- $name: started"
  timeout -k 10 "$deadline" "$bin" --exact "$name" --nocapture --test-threads=1 \
    > "$out/tests/$name.log" 2>&1
  r=$?
  case $r in
    0) status=ok ;;
    124 | 137) status=TIMEOUT; echo "!! $name: killed at its deadline of $deadline s" >> "$out/tests/$name.log" ;;
    *) status=FAILED ;;
  esac
  printf '%s\t%s\t%s\n' "$name" "$status" $(( $(date +%s) - t0 )) >> "$out/results.tsv"
  rm -f "$out/running/$name"
  echo "-- $name: $status in $(( $(date +%s) - t0 )) s"
}

pids=() # the running tests (not the captures)
while IFS=$'\t' read -r bin name; do
  while :; do
    alive=()
    for p in "${pids[@]}"; do kill -0 "$p" 2>/dev/null && alive+=("$p"); done
    pids=("${alive[@]}")
    [ ${#pids[@]} -lt "$jobs" ] && break
    wait -n "${pids[@]}" 2>/dev/null || true
  done
  run_test "$bin" "$name" < /dev/null &
  pids+=($!)
done < "$out/plan.tsv"
[ ${#pids[@]} = 0 ] || wait "${pids[@]}"
echo "== vcan: tests ended at ${SECONDS} s in the VM"
sleep 0.2
kill "${dumps[@]}" 2>/dev/null
wait "${dumps[@]}" 2>/dev/null

# Every test's output, in the plan's order.
while IFS=$'\t' read -r bin name; do
  echo "=== $name"
  cat "$out/tests/$name.log" 2>/dev/null
done < "$out/plan.tsv"

# Bus load: the gpc HIL run's frames replayed at 1 kHz onto vcan0 (free now) under canbusload.
if [ -s "$out/candump-hil-gpc.log" ]; then
  timeout -k 5 120 "$py" "$root/tests/python/busload_check.py" "$out/candump-hil-gpc.log" vcan0 \
    "$QUARTET_BIN_DIR/quartet" "$out" 2>&1 | tee "$out/busload-check.log"
else
  echo "busload check: not run (no capture of the gpc HIL run)" | tee "$out/busload-check.log"
fi
if [ -s "$out/candump-hil-cia402-gpc.log" ]; then
  timeout -k 5 120 "$py" "$root/tests/python/busload_check.py" "$out/candump-hil-cia402-gpc.log" vcan0 \
    "$QUARTET_BIN_DIR/quartet" "$out" cia402 2>&1 | tee "$out/busload-cia402-check.log"
else
  echo "busload check cia402: not run (no capture of the CiA 402 HIL run)" | tee "$out/busload-cia402-check.log"
fi
echo "== vcan: bus-load checks ended at ${SECONDS} s in the VM"
echo "vcan: kernel $(uname -r)"
exit 0
