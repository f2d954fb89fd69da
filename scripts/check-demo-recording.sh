#!/usr/bin/env bash
# A 3 s lockstep demo recording, checked by tools nobody here wrote: the Python mcap reader
# (check_mcap.py), pymcap-cli doctor; then `quartet analyze` of it, every metric recomputed
# in Python (check_analysis.py), and the recordings page's pandas example (docs/recordings.md) against analyze's RMS;
# then its export to the fleet dataset, read by pyarrow (check_dataset.py); then the live
# view of a demo, by a websockets client of the Foxglove protocol (check_live.py).
# Usage: scripts/check-demo-recording.sh QUARTET_BINARY   (files in target/test-logs/)
set -euo pipefail
cd "$(dirname "$0")/.."
source scripts/python-env.sh
quartet=$1
rec=target/test-logs/demo.mcap
out=target/test-logs/demo.analysis
mkdir -p target/test-logs
rm -rf "$rec" "$out"
"$quartet" demo --lockstep --duration 3 --record "$rec"
"$QUARTET_PY" tests/python/check_mcap.py "$rec"
"$(dirname "$QUARTET_PY")/pymcap-cli" doctor "$rec" | tail -n 2
"$quartet" analyze "$rec" --out "$out"
"$QUARTET_PY" tests/python/check_analysis.py "$rec" "$out/metrics.json"
# The README's pandas example prints the RMS error analyze computed.
line=$("$QUARTET_PY" docs/examples/read_recording.py "$rec")
want=$("$QUARTET_PY" -c 'import json,sys; print("%.4f" % json.load(open(sys.argv[1]))["tracking"]["position_mm"]["rms"])' "$out/metrics.json")
echo "pandas example: $line"
[[ "$line" == *"RMS error $want mm"* ]] || { echo "pandas example: expected RMS error $want mm"; exit 1; }
# The fleet dataset of it and of an earlier recording, read by pyarrow.
dataset=target/test-logs/demo.dataset
rm -rf "$dataset"
"$quartet" export "$rec" tests/fixtures/f082af7/demo-gpc.mcap --dataset "$dataset" --frames
"$QUARTET_PY" tests/python/check_dataset.py "$dataset" "$rec" "$out/metrics.json"
"$QUARTET_PY" tests/python/check_live.py "$quartet" target/test-logs/live
