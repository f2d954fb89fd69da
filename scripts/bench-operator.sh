#!/usr/bin/env bash
# The operation benchmark of issue 15: `quartet demo` with its operator socket and live view,
# quiet (nobody connects) and loaded (a live client reading every channel, a stalled
# client, 20 clients connecting and leaving, 1000 requests on the socket), lockstep and on
# the wall clock, in one invocation; the loop's lateness and compute percentiles side by
# side with their ratios, the daemon's resident memory, the live client's rate.
# A benchmark, not a test: run it on a quiet machine (about 4 minutes at --seconds 60).
#
#   scripts/bench-operator.sh [--seconds 60] [--out DIR]
#
# Leaves in DIR (default target/bench-operator/<time>/): each run's recording, stderr and
# analysis, square.toml (the motion), table.txt (what is printed).
set -euo pipefail
cd "$(dirname "$0")/.."

seconds=60
out=""
while [ $# -gt 0 ]; do
    case "$1" in
        --seconds) seconds="$2"; shift 2 ;;
        --out) out="$2"; shift 2 ;;
        -h|--help) sed -n '2,10p' "$0" | sed 's/^# \{0,1\}//'; exit 0 ;;
        *) echo "bench-operator: unknown argument '$1' (see --help)" >&2; exit 2 ;;
    esac
done
case "$seconds" in
    ''|*[!0-9]*|0) echo "bench-operator: --seconds must be a whole number of seconds > 0, got '$seconds'" >&2; exit 2 ;;
esac
out="${out:-target/bench-operator/$(date +%Y%m%dT%H%M%S)}"
if [ -e "$out" ] && [ -n "$(ls -A "$out")" ]; then
    echo "bench-operator: $out is not empty; choose another --out (recordings are never replaced)" >&2
    exit 2
fi
mkdir -p "$out"
source scripts/python-env.sh
cargo build --release -q -p quartet
"$QUARTET_PY" tests/python/bench_operator.py target/release/quartet "$out" "$seconds" | tee "$out/table.txt"
echo "bench-operator: results in $out" >&2
