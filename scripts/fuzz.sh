#!/usr/bin/env bash
# Coverage-guided fuzzing (cargo-fuzz, libFuzzer) of every parser of outside input:
#   dbc_decode         both generated codecs, SDO, ds402 statusword, candump ID#HEX text
#   daemon_config      the daemon's TOML configuration
#   robot_description  the robot description (and the as-built robot it makes)
#   fault_plan         the emulator's fault plan
#   mcap_reader        the tolerant MCAP reader and analyze's metrics and report
#   trajectory_file    trajectory files (waypoints, samples) through the whole check
#   operator_request   operator requests as lines on a real operator socket
# Each target runs for SECONDS (default 600) with a 2 GB RSS limit, a 1 GB limit on any one
# allocation and a 10 s limit per input: a crash, a hang or an unbounded allocation fails it.
# Ends with a table (runs, executions per second, coverage, corpus, result) and a non-zero
# exit if any target failed; a failing input is kept under target/fuzz/artifacts/.
#
# Usage: scripts/fuzz.sh [SECONDS] [TARGET...]
# Needs the nightly toolchain (rustup) for the sanitizer; installs cargo-fuzz into
# target/tools on first use.
set -euo pipefail
cd "$(dirname "$0")/.."
case "${1:-}" in
  -h | --help) sed -n '2,16p' "$0" | sed 's/^# \{0,1\}//'; exit 0 ;;
esac
seconds=${1:-600}
[[ "$seconds" =~ ^[0-9]+$ ]] && [ "$seconds" -gt 0 ] \
  || { echo "error: SECONDS must be a positive whole number, got '$seconds'" >&2; exit 2; }
shift || true
all=(dbc_decode daemon_config robot_description fault_plan mcap_reader trajectory_file operator_request)
targets=("${@:-${all[@]}}")
for t in "${targets[@]}"; do
  [[ " ${all[*]} " == *" $t "* ]] \
    || { echo "error: unknown target '$t' (one of: ${all[*]})" >&2; exit 2; }
done
rustup run nightly rustc --version >/dev/null 2>&1 \
  || { echo "error: fuzzing needs the nightly toolchain: rustup toolchain install nightly" >&2; exit 2; }

tools=$PWD/target/tools
if [ ! -x "$tools/bin/cargo-fuzz" ]; then
  echo "installing cargo-fuzz into $tools (once)"
  cargo install -q --locked --root "$tools" cargo-fuzz@0.13.1
fi
export PATH=$tools/bin:$PATH

work=$PWD/target/fuzz
mkdir -p "$work/corpus" "$work/artifacts" "$work/logs"
# The reader's seed: a real recording of today's format, 50 cycles.
if [[ " ${targets[*]} " == *" mcap_reader "* ]] && [ ! -s "$work/seed.mcap" ]; then
  cargo run -q --release -p quartet -- demo --lockstep --duration 0.05 \
    --record "$work/seed.mcap" >/dev/null
fi

declare -a rows
failed=0
for t in "${targets[@]}"; do
  corpus=$work/corpus/$t
  mkdir -p "$corpus" "$work/artifacts/$t"
  cp -n fuzz/seeds/"$t"/* "$corpus"/ 2>/dev/null || true
  [ "$t" = mcap_reader ] && cp -n "$work/seed.mcap" "$corpus"/
  echo "=== $t: $seconds s"
  log=$work/logs/$t.log
  set +e
  # The outer timeout is the deadline of last resort (build time plus the run plus slack).
  timeout -k 10 $((seconds + 900)) cargo +nightly fuzz run --fuzz-dir fuzz --target-dir "$work/build" "$t" "$corpus" -- \
    -max_total_time="$seconds" -rss_limit_mb=2048 -malloc_limit_mb=1024 -timeout=10 \
    -artifact_prefix="$work/artifacts/$t/" -print_final_stats=1 >"$log" 2>&1
  rc=$?
  set -e
  runs=$(grep -Eo 'stat::number_of_executed_units: *[0-9]+' "$log" | grep -Eo '[0-9]+$' || echo 0)
  speed=$(grep -Eo 'stat::average_exec_per_sec: *[0-9]+' "$log" | grep -Eo '[0-9]+$' || echo 0)
  cov=$(grep -Eo 'cov: [0-9]+' "$log" | tail -n 1 | grep -Eo '[0-9]+' || echo 0)
  files=$(find "$corpus" -type f | wc -l)
  if [ "$rc" = 0 ]; then
    result=ok
  else
    failed=1
    result="FAILED (exit $rc): $(grep -Em1 'ERROR: libFuzzer|panicked at|deadly signal|out-of-memory|timeout' "$log" || tail -n 1 "$log")"
  fi
  rows+=("$(printf '%-18s %10s %8s %6s %7s  %s' "$t" "$runs" "$speed" "$cov" "$files" "$result")")
  tail -n 3 "$log"
done
echo
printf '%-18s %10s %8s %6s %7s  %s\n' target runs exec/s cov corpus result
printf '%s\n' "${rows[@]}"
echo "(logs: $work/logs; failing inputs: $work/artifacts)"
exit $failed
