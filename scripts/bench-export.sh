#!/usr/bin/env bash
# What `quartet export` costs: a lockstep gpc demo recorded for each of --seconds (default
# "600 3600"), then exported (with and without --frames) into a fresh dataset, with the wall
# time and the peak resident memory (/usr/bin/time) of each export, and the Parquet's size
# against the MCAP's. Release binaries (built if absent). A benchmark, not a test.
#
#   scripts/bench-export.sh [--seconds "600 3600"] [--out DIR]
#
# Leaves in DIR (default target/bench-export/): run-<seconds>.mcap, table.txt.
set -euo pipefail
cd "$(dirname "$0")/.."

seconds="600 3600"
out=target/bench-export
while [ $# -gt 0 ]; do
    case "$1" in
        --seconds) seconds="$2"; shift 2 ;;
        --out) out="$2"; shift 2 ;;
        -h|--help) sed -n '2,9p' "$0" | sed 's/^# \{0,1\}//'; exit 0 ;;
        *) echo "error: unknown argument $1 (see --help)" >&2; exit 2 ;;
    esac
done
cargo build -q --release -p quartet -p quartet-fleet
bin=target/release
mkdir -p "$out"
table="$out/table.txt"
{
    echo "quartet export, $(date -u +%F), $(nproc) CPUs, $(uname -r)"
    printf '%-10s %-8s %10s %12s %8s %10s %12s\n' "recording" "frames" "MCAP MB" "Parquet MB" "ratio" "time s" "peak RSS MB"
} > "$table"
for s in $seconds; do
    rec="$out/run-$s.mcap"
    if [ ! -f "$rec" ]; then
        echo "== recording $s s (lockstep gpc)"
        "$bin/quartet" demo --lockstep --duration "$s" --record "$rec" > /dev/null
    fi
    mcap_mb=$(awk "BEGIN {printf \"%.1f\", $(stat -c %s "$rec") / 1e6}")
    for frames in no yes; do
        ds="$out/ds-$s-$frames"
        rm -rf "$ds"
        flag=()
        [ "$frames" = yes ] && flag=(--frames)
        echo "== export $s s, frames $frames"
        /usr/bin/time -f '%e %M' -o "$out/time.txt" "$bin/quartet" export "$rec" --dataset "$ds" "${flag[@]}"
        read -r wall rss_kb < "$out/time.txt"
        pq=$(find "$ds" -name '*.parquet' -printf '%s\n' | awk '{s+=$1} END {print s}')
        pq_mb=$(awk "BEGIN {printf \"%.1f\", $pq / 1e6}")
        ratio=$(awk "BEGIN {printf \"%.2f\", $pq / $(stat -c %s "$rec")}")
        rss_mb=$(awk "BEGIN {printf \"%.0f\", $rss_kb / 1024}")
        printf '%-10s %-8s %10s %12s %8s %10s %12s\n' "${s} s" "$frames" "$mcap_mb" "$pq_mb" "$ratio" "$wall" "$rss_mb" >> "$table"
    done
done
cat "$table"
