#!/usr/bin/env bash
# The fleet at scale, measured (a benchmark, not a test):
#  1. campaign throughput: the same grid of --small-runs lockstep runs with --jobs 1 and
#     --jobs 2 (runs per hour, the ratio, CPU ms per simulated second, cores kept busy),
#     beside what the machine gives two CPU-bound processes (two `quartet demo --lockstep`
#     unrecorded, one after the other and both at once): the ceiling of the ratio here;
#     --repeat rounds and their medians;
#  2. a campaign dataset of --runs runs × --seconds s (default 200 × 60 s: 12 M cycles), and
#     copies of it at 2× and 4× (every run's partitions again under new run ids);
#  3. every standard report on DataFusion (`quartet fleet`) and DuckDB (the same SQL), the
#     median of --repeat, at 1×, 2× and 4×: a table of times and ratios.
# Release binaries (built if absent); DuckDB into target/benchenv. Data in target/bench-fleet
# (kept: a second invocation reuses the dataset; --fresh makes it again).
#
#   scripts/bench-fleet.sh [--runs 200] [--seconds 60] [--small-runs 8] [--repeat 3] [--fresh]
#                          [--throughput-only]
set -euo pipefail
cd "$(dirname "$0")/.."
runs=200
seconds=60
small=8
repeat=3
fresh=0
only=0
while [ $# -gt 0 ]; do
    case "$1" in
        --runs) runs="$2"; shift 2 ;;
        --seconds) seconds="$2"; shift 2 ;;
        --small-runs) small="$2"; shift 2 ;;
        --repeat) repeat="$2"; shift 2 ;;
        --fresh) fresh=1; shift ;;
        --throughput-only) only=1; shift ;;
        -h|--help) sed -n '2,16p' "$0" | sed 's/^# \{0,1\}//'; exit 0 ;;
        *) echo "error: unknown argument $1 (see --help)" >&2; exit 2 ;;
    esac
done
cargo build -q --release -p quartet -p quartet-fleet
bin=target/release
out=target/bench-fleet
[ $fresh = 1 ] && rm -rf "$out"
mkdir -p "$out"
venv=target/benchenv
if [ ! -x "$venv/bin/python" ]; then
    python3 -m venv "$venv"
    "$venv/bin/python" -m pip install -q --disable-pip-version-check duckdb==1.4.4
fi
seeds() { seq -s, 1 "$1"; }
echo "quartet fleet benchmark, $(date -u +%F), $(nproc) CPUs, $(uname -r)"

# 1. Throughput: jobs 1 against jobs 2, the same grid, one invocation.
half=$(( (small + 1) / 2 ))
cat > "$out/small.toml" <<GRID
name = "throughput"
duration_s = 20.0
robot_seed = [$(seeds "$half")]
[grid]
controller = ["gpc", "psd-projection"]
GRID
# Each round: the grid with --jobs 1, then --jobs 2, then the machine's own ceiling (two
# CPU-bound processes, one after the other, then at once); --repeat rounds, their medians.
# "cores" is CPU time over wall time: what a --jobs 1 campaign already keeps busy bounds its
# ratio to nproc / cores.
one() { "$bin/quartet" demo --lockstep --duration 20 > /dev/null 2>&1; }
median() { sort -g | awk '{v[NR] = $1} END {print (NR % 2) ? v[(NR + 1) / 2] : (v[NR / 2] + v[NR / 2 + 1]) / 2}'; }
printf '%-6s %-5s %5s %8s %10s %14s %6s\n' round jobs runs "wall s" "runs/hour" "CPU ms/sim s" cores
ratios=() ceilings=() cores1=()
for round in $(seq 1 "$repeat"); do
    declare -A rate
    for j in 1 2; do
        rm -rf "$out/small-$j"
        /usr/bin/time -f '%e %U %S' -o "$out/time-$j" "$bin/quartet-fleet" campaign "$out/small.toml" \
            --dataset "$out/small-$j" --jobs "$j" 2> "$out/small-$j.log"
        read -r wall user sys < "$out/time-$j"
        sim=$(cat "$out/small-$j/_campaign/throughput/"*.log | grep -o 'for [0-9.]* s of simulated running' | awk '{s+=$2} END {print s}')
        runs_done=$(ls "$out/small-$j/_campaign/throughput/"*.mcap | wc -l)
        rate[$j]=$(awk -v n="$runs_done" -v w="$wall" 'BEGIN {printf "%.0f", n / w * 3600}')
        cpu=$(awk -v u="$user" -v s="$sys" -v t="$sim" 'BEGIN {printf "%.1f", (u + s) * 1000 / t}')
        cores=$(awk -v u="$user" -v s="$sys" -v w="$wall" 'BEGIN {printf "%.2f", (u + s) / w}')
        [ "$j" = 1 ] && cores1+=("$cores")
        printf '%-6s %-5s %5s %8s %10s %14s %6s\n' "$round" "$j" "$runs_done" "$wall" "${rate[$j]}" "$cpu" "$cores"
    done
    ratio=$(awk -v a="${rate[1]}" -v b="${rate[2]}" 'BEGIN {printf "%.2f", b / a}')
    t0=$(date +%s.%N); one; one; t1=$(date +%s.%N); one & one & wait; t2=$(date +%s.%N)
    ceiling=$(awk -v a="$t0" -v b="$t1" -v c="$t2" 'BEGIN {printf "%.2f", (b - a) / (c - b)}')
    ratios+=("$ratio") ceilings+=("$ceiling")
    echo "       jobs 2 / jobs 1: $ratio x the runs per hour; the machine (two lockstep demos at once against one after the other): $ceiling x"
done
m_ratio=$(printf '%s\n' "${ratios[@]}" | median)
m_ceiling=$(printf '%s\n' "${ceilings[@]}" | median)
m_cores=$(printf '%s\n' "${cores1[@]}" | median)
awk -v r="$m_ratio" -v c="$m_ceiling" -v k="$m_cores" -v n="$(nproc)" -v R="$repeat" 'BEGIN {
    printf "median of %d: jobs 2 / jobs 1 %.2f x; the machine %.2f x; --jobs 1 keeps %.2f cores busy, so %d cores give it at most %.2f x\n", R, r, c, k, n, n / k }'
[ $only = 1 ] && exit 0

# 2. The dataset: --runs runs of --seconds, then 2x and 4x copies.
per=$(( (runs + 7) / 8 ))
cat > "$out/grid.toml" <<GRID
name = "bench"
duration_s = $seconds
robot_seed = [$(seeds "$per")]
[grid]
controller = ["gpc", "psd-projection"]
"rig.name" = ["rig-a", "rig-b", "rig-c", "rig-d"]
GRID
t0=$(date +%s)
"$bin/quartet-fleet" campaign "$out/grid.toml" --dataset "$out/x1" --jobs "$(nproc)"
echo "dataset x1: made (or found) in $(( $(date +%s) - t0 )) s"
copy() { # copy SRC DST: SRC's tables with each run's partitions again under a new run id
    local src=$1 dst=$2 k=$3
    [ -d "$dst" ] && return 0
    mkdir -p "$dst"
    for t in runs cycles events; do cp -r "$src/$t" "$dst/"; done
    for i in $(seq 2 "$k"); do
        for t in runs cycles events; do
            (cd "$src/$t" && find . -mindepth 3 -maxdepth 3 -type d -name 'run=*') | while read -r d; do
                nd="${d%run=*}run=${d##*run=}-copy$i"
                mkdir -p "$dst/$t/$nd"
                cp "$src/$t/$d/"*.parquet "$dst/$t/$nd/"
            done
        done
    done
}
copy "$out/x1" "$out/x2" 2
copy "$out/x1" "$out/x4" 4
for d in x1 x2 x4; do
    echo "dataset $d: $(find "$out/$d/runs" -name '*.parquet' | wc -l) runs, $(du -sh "$out/$d" | cut -f1)"
done

# 3. The reports, both engines.
"$venv/bin/python" tests/python/bench_fleet.py "$bin/quartet-fleet" --repeat "$repeat" \
    "$out/x1" "$out/x2" "$out/x4"
