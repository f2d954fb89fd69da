#!/usr/bin/env bash
# Runs inside the VM (or directly on a host with vcan): sets up the interfaces, records
# vcan0 and vcan4 with candump, runs the vcan test binaries, checks the captures with
# cantools (and vcan4's against the HIL runs' MCAP files), prints the drills' figures.
# Usage: inside.sh OUT_DIR PYTHON
set -uo pipefail
out=$1
py=$2
root=$(cd "$(dirname "$0")/../.." && pwd)
export PYTHONDONTWRITEBYTECODE=1 QUARTET_VCAN_OUT="$out"
modprobe vcan 2>/dev/null || true
# vcan0: SocketCAN round trip (candump-checked); vcan1: down on purpose; vcan2: timeouts;
# vcan3: filters and the plantsim process; vcan4: HIL runs (candump-checked against their
# MCAP files); vcan5..vcan11: fault drills and the third-party drive, one interface each (tests of one binary run in parallel).
for i in $(seq 0 11); do
  ip link show vcan$i >/dev/null 2>&1 || ip link add dev vcan$i type vcan
  if [ $i = 1 ]; then ip link set down vcan1; else ip link set up vcan$i; fi || exit 1
done
export QUARTET_PY="$py"

# Big receive buffers: on the emulated CPU candump falls behind the bus now and then.
sysctl -qw net.core.rmem_max=33554432 2>/dev/null || true
candump -L -r 16777216 vcan4 > "$out/candump-hil.log" &
dump_hil=$!
candump -L -r 16777216 vcan0 > "$out/candump.log" &
dump=$!
sleep 0.5
rc=0
for bin in $(cat "$out/binaries"); do
  "$bin" --test-threads=2 --nocapture 2>&1 | tee -a "$out/vcan-tests.log"
  r=${PIPESTATUS[0]}
  [ "$r" = 0 ] || rc=$r
done
sleep 0.2
kill $dump $dump_hil 2>/dev/null
wait $dump $dump_hil 2>/dev/null
"$py" "$root/tests/python/check_candump.py" "$out/candump.log" "$out/sent.jsonl" 2>&1 | tee "$out/candump-check.log"
r=${PIPESTATUS[0]}
[ "$r" = 0 ] || rc=$r
"$py" "$root/tests/python/check_hil_candump.py" "$out/candump-hil.log" "$out"/hil-*.mcap 2>&1 | tee "$out/hil-candump-check.log"
r=${PIPESTATUS[0]}
[ "$r" = 0 ] || rc=$r
# Bus load: the gpc HIL run's frames replayed at 1 kHz onto vcan0 (free now) under canbusload.
"$py" "$root/tests/python/busload_check.py" "$out/candump-hil.log" vcan0 "$QUARTET_BIN_DIR/quartet" "$out" 2>&1 | tee "$out/busload-check.log"
r=${PIPESTATUS[0]}
[ "$r" = 0 ] || rc=$r
echo "== drills (measured figures)"
grep -h '^drill:' "$out/vcan-tests.log" | sed 's/^/  /'
ran=$(grep -Eo 'test result: [a-zA-Z]+\. [0-9]+ passed; [0-9]+ failed' "$out/vcan-tests.log" | awk '{p+=$4; f+=$6} END {print p+0, f+0}')
echo "vcan: $(echo $ran | cut -d' ' -f1) tests passed, $(echo $ran | cut -d' ' -f2) failed (kernel $(uname -r))"
exit $rc
