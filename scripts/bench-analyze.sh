#!/usr/bin/env bash
# What `quartet analyze` costs: a lockstep gpc demo recorded for each of --seconds (default
# "600 3600"; the recordings of scripts/bench-export.sh are reused), then analysed (metrics,
# report and figures) into a fresh folder, with the wall and CPU time and the peak resident
# memory (/usr/bin/time) of each, and the peak per MB of recording. Release binary (built if
# absent). A benchmark, not a test: memory should stay flat as the recording grows.
#
#   scripts/bench-analyze.sh [--seconds "600 3600 14400"] [--out DIR]
#
# Leaves in DIR (default target/bench-export/): run-<seconds>.mcap, analyze-table.txt.
set -euo pipefail
cd "$(dirname "$0")/.."

seconds="600 3600"
out=target/bench-export
while [ $# -gt 0 ]; do
    case "$1" in
        --seconds) seconds="$2"; shift 2 ;;
        --out) out="$2"; shift 2 ;;
        -h|--help) sed -n '2,10p' "$0" | sed 's/^# \{0,1\}//'; exit 0 ;;
        *) echo "error: unknown argument $1 (see --help)" >&2; exit 2 ;;
    esac
done
cargo build -q --release -p quartet
bin=target/release
mkdir -p "$out"
table="$out/analyze-table.txt"
{
    echo "quartet analyze, $(date -u +%F), $(nproc) CPUs, $(uname -r)"
    printf '%-10s %10s %10s %10s %12s\n' "recording" "MCAP MB" "wall s" "CPU s" "peak RSS MB"
} > "$table"
for s in $seconds; do
    rec="$out/run-$s.mcap"
    if [ ! -f "$rec" ]; then
        echo "== recording $s s (lockstep gpc)"
        "$bin/quartet" demo --lockstep --duration "$s" --record "$rec" > /dev/null
    fi
    an="$out/analysis-$s"
    rm -rf "$an"
    echo "== analyze $s s"
    /usr/bin/time -f '%e %U %S %M' -o "$out/time.txt" "$bin/quartet" analyze "$rec" --out "$an" > /dev/null
    read -r wall user sys rss_kb < "$out/time.txt"
    mcap_mb=$(awk "BEGIN {printf \"%.1f\", $(stat -c %s "$rec") / 1e6}")
    cpu=$(awk "BEGIN {printf \"%.2f\", $user + $sys}")
    rss_mb=$(awk "BEGIN {printf \"%.0f\", $rss_kb / 1024}")
    printf '%-10s %10s %10s %10s %12s\n' "${s} s" "$mcap_mb" "$wall" "$cpu" "$rss_mb" >> "$table"
done
cat "$table"
