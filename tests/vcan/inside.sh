#!/usr/bin/env bash
# Runs inside the VM (or directly on a host with vcan): sets up the interfaces, records
# vcan0 with candump, runs the vcan test binaries, checks the capture with cantools.
# Usage: inside.sh OUT_DIR PYTHON
set -uo pipefail
out=$1
py=$2
root=$(cd "$(dirname "$0")/../.." && pwd)
export PYTHONDONTWRITEBYTECODE=1 QUARTET_VCAN_OUT="$out"
modprobe vcan 2>/dev/null || true
ip link show vcan0 >/dev/null 2>&1 || ip link add dev vcan0 type vcan
ip link show vcan1 >/dev/null 2>&1 || ip link add dev vcan1 type vcan   # stays down on purpose
ip link show vcan2 >/dev/null 2>&1 || ip link add dev vcan2 type vcan
ip link show vcan3 >/dev/null 2>&1 || ip link add dev vcan3 type vcan   # plantsim process tests
ip link set up vcan0 && ip link set up vcan2 && ip link set up vcan3 && ip link set down vcan1 || exit 1

candump -L vcan0 > "$out/candump.log" &
dump=$!
sleep 0.5
rc=0
for bin in $(cat "$out/binaries"); do
  "$bin" --test-threads=2 --nocapture 2>&1 | tee -a "$out/vcan-tests.log"
  r=${PIPESTATUS[0]}
  [ "$r" = 0 ] || rc=$r
done
sleep 0.2
kill $dump 2>/dev/null
wait $dump 2>/dev/null
"$py" "$root/tests/python/check_candump.py" "$out/candump.log" "$out/sent.jsonl" 2>&1 | tee "$out/candump-check.log"
r=${PIPESTATUS[0]}
[ "$r" = 0 ] || rc=$r
ran=$(grep -Eo 'test result: [a-zA-Z]+\. [0-9]+ passed; [0-9]+ failed' "$out/vcan-tests.log" | awk '{p+=$4; f+=$6} END {print p+0, f+0}')
echo "vcan: $(echo $ran | cut -d' ' -f1) tests passed, $(echo $ran | cut -d' ' -f2) failed (kernel $(uname -r))"
exit $rc
