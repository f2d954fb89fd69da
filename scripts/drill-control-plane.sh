#!/usr/bin/env bash
# The control plane's load drill (issue 29): ROUNDS daemons (`quartet demo --lockstep` with
# its operator socket and live view), each under 100 idle, 100 slowloris and 100 garbage
# clients on the socket and 100 on the live view, each sent one `quartet ctl safe-stop`:
# every answer within 100 ms, every daemon ended in its safe-stop, its peak memory under
# the load. A drill, not a test: about 2 s a round.
#
#   scripts/drill-control-plane.sh [--rounds 100] [--out DIR]
set -euo pipefail
cd "$(dirname "$0")/.."
rounds=100
out=""
while [ $# -gt 0 ]; do
    case "$1" in
        --rounds) rounds="$2"; shift 2 ;;
        --out) out="$2"; shift 2 ;;
        -h|--help) sed -n '2,8p' "$0" | sed 's/^# \{0,1\}//'; exit 0 ;;
        *) echo "drill-control-plane: unknown argument '$1' (see --help)" >&2; exit 2 ;;
    esac
done
case "$rounds" in
    ''|*[!0-9]*|0) echo "drill-control-plane: --rounds must be a whole number > 0, got '$rounds'" >&2; exit 2 ;;
esac
out="${out:-target/drill-control-plane/$(date +%Y%m%dT%H%M%S)}"
mkdir -p "$out"
ulimit -n 4096 2>/dev/null || true # the drill's own 400 connections
source scripts/python-env.sh
cargo build --release -q -p quartet
"$QUARTET_PY" tests/python/drill_control_plane.py target/release/quartet "$out" "$rounds" | tee "$out/table.txt"
