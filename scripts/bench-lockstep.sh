#!/usr/bin/env bash
# What a lockstep run costs in CPU: `quartet demo --lockstep` of each controller and drive
# profile for --seconds of motion (default 20), with the emulated drives in the loop's thread
# (the default) and on a thread of their own (--drives-thread), each --repeat times (default 3);
# CPU time (user + system, /usr/bin/time) per simulated second of the run, median of the
# repeats, and the ratio of the two forms. Release binary (built if absent). A benchmark,
# not a test: CPU time is steadier than wall time on a shared machine.
#
#   scripts/bench-lockstep.sh [--seconds 20] [--repeat 3] [--controllers "gpc psd-projection"]
#                             [--profiles "quartet cia402"]
set -euo pipefail
cd "$(dirname "$0")/.."

seconds=20
repeat=3
controllers="gpc psd-projection"
profiles="quartet cia402"
while [ $# -gt 0 ]; do
    case "$1" in
        --seconds) seconds="$2"; shift 2 ;;
        --repeat) repeat="$2"; shift 2 ;;
        --controllers) controllers="$2"; shift 2 ;;
        --profiles) profiles="$2"; shift 2 ;;
        -h|--help) sed -n '2,10p' "$0" | sed 's/^# \{0,1\}//'; exit 0 ;;
        *) echo "error: unknown argument $1 (see --help)" >&2; exit 2 ;;
    esac
done
cargo build -q --release -p quartet
bin=target/release/quartet
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT
median() { sort -n | awk '{v[NR]=$1} END {print v[int((NR+1)/2)]}'; }
echo "quartet demo --lockstep, $(date -u +%F), $(nproc) CPUs, $(uname -r): CPU ms per simulated second (median of $repeat)"
printf '%-18s %-9s %14s %14s %8s\n' "controller" "drives" "one thread" "two threads" "ratio"
for p in $profiles; do
    for c in $controllers; do
        declare -A med=()
        for form in one two; do
            flag=()
            [ "$form" = two ] && flag=(--drives-thread)
            for i in $(seq "$repeat"); do
                /usr/bin/time -f '%U %S' -o "$tmp/time" "$bin" demo --lockstep --controller "$c" \
                    --profile "$p" --duration "$seconds" "${flag[@]}" 2> "$tmp/err" > /dev/null
                sim=$(grep -o 'for [0-9.]* s of simulated running' "$tmp/err" | awk '{print $2}')
                read -r u s < "$tmp/time"
                awk "BEGIN {printf \"%.1f\n\", ($u + $s) * 1000 / $sim}"
            done | median > "$tmp/$form"
            med[$form]=$(cat "$tmp/$form")
        done
        printf '%-18s %-9s %14s %14s %8s\n' "$c" "$p" "${med[one]}" "${med[two]}" \
            "$(awk "BEGIN {printf \"%.2f\", ${med[one]} / ${med[two]}}")"
    done
done
