#!/usr/bin/env bash
# The one test command: everything the project tests, on a fresh machine.
#   formatting and lints, every cargo test (unit, property, integration, doc),
#   the cantools cross-check of the DBC codec, the fleet's reports on Spark against
#   DataFusion, and the vcan suite on real SocketCAN (inside a virtme-ng VM where the host
#   kernel has none).
# Installs what it needs (Python packages into target/pyenv and target/sparkenv; as root,
# Java 17 and the VM's Debian packages). Ends with one line 'all: N passed, M failed, K not run'.
#
# Usage: scripts/test.sh            everything
#        scripts/test.sh --quick    everything but the vcan suite (for iteration)
# Every step has a deadline (a hung step fails, it never holds the suite).
set -euo pipefail
cd "$(dirname "$0")/.."
quick=0
case "${1:-}" in
  --quick) quick=1 ;;
  "") ;;
  -h | --help) sed -n '2,12p' "$0" | sed 's/^# \{0,1\}//'; exit 0 ;;
  *) echo "error: unknown argument '$1' (try --quick or --help)" >&2; exit 2 ;;
esac
t_start=$(date +%s)
log=target/test-logs
mkdir -p "$log"
source scripts/python-env.sh

declare -a names results
passed=0
failed=0
not_run=0
step_limit=1800 # s, the most any one step may take
# `timeout` runs each step in a process group of its own, which a Ctrl-C at the terminal does
# not reach: on SIGINT/SIGTERM the running step is stopped here (timeout passes the signal to
# its whole group), and the suite ends with 130.
step_pid=""
step_name=""
interrupted() {
  trap - INT TERM
  if [ -n "$step_pid" ]; then
    kill -TERM "$step_pid" 2>/dev/null || true
    wait "$step_pid" 2>/dev/null || true
  fi
  echo
  echo "!! interrupted: stopped the running step (${step_name:-none}); nothing else runs" >&2
  exit 130
}
trap interrupted INT TERM
step() { # step NAME LOGFILE COMMAND...
  local name=$1 file=$2
  shift 2
  local t0=$(date +%s)
  echo
  echo "=== $name"
  set +e
  exec 3> >(tee "$log/$file")
  local tee_pid=$!
  step_name=$name
  timeout -k 10 "$step_limit" "$@" >&3 2>&1 &
  step_pid=$!
  exec 3>&-
  wait "$step_pid"
  local rc=$?
  step_pid=""
  wait "$tee_pid" 2>/dev/null
  set -e
  [ "$rc" = 124 ] && echo "!! $name: timed out after $step_limit s" | tee -a "$log/$file"
  names+=("$name")
  results+=("$([ "$rc" = 0 ] && echo ok || echo "FAILED (exit $rc)") in $(( $(date +%s) - t0 )) s")
  return $rc
}
count() { # count LOGFILE REGEX [tally]: sums 'N passed' / 'M failed' of matching lines into
  # $counted; with 'tally', adds them to the final line (test cases, not assertions)
  local p f
  read -r p f < <(grep -Eo "$2" "$log/$1" | grep -Eo '[0-9]+ passed[;,] [0-9]+ failed' \
    | awk '{p+=$1; f+=$3} END {print p+0, f+0}')
  if [ "${3:-}" = tally ]; then
    passed=$((passed + p))
    failed=$((failed + f))
  fi
  counted="$p passed, $f failed" counted_pass=$p counted_fail=$f
}
script_result() { # a Python check script counts as one test on the final line
  if [ "$1" = 0 ]; then passed=$((passed + 1)); else failed=$((failed + 1)); fi
}
vcan_checks=""
check_line() { # check_line LOGFILE PREFIX: one check of the vcan suite, by its result line
  local l
  l=$(grep -h "^$2" "$log/$1" | tail -n 1 || true)
  if [ -z "$l" ] || [[ "$l" == *"not run"* ]]; then
    not_run=$((not_run + 1))
    l=${l:-$2 not run}
  elif [[ "$l" =~ \ 0\ failed ]]; then
    passed=$((passed + 1))
  else
    failed=$((failed + 1))
  fi
  vcan_checks+="$l"$'\n'
}

status=0
step "rustfmt" fmt.log cargo fmt --all -- --check || status=1
step "clippy" clippy.log cargo clippy -q --workspace --all-targets --features quartet-tests/vcan -- -D warnings || status=1
# The library crates' documentation builds without a broken link (its examples run as
# doc tests in the next step).
step "cargo doc" doc.log env RUSTDOCFLAGS="-D warnings" cargo doc -q --no-deps --workspace --exclude quartet --exclude quartet-fleet --exclude quartet-tests --exclude quartet-testkit || status=1
# With cargo-nextest (this machine kind has it) the test binaries' tests run two at a time
# across binaries, each in its own process within .config/nextest.toml's bound, where `cargo
# test` runs the binaries one after the other (the two timed in docs/measurements.md, "The
# suite"); the doc tests, which nextest does not run, after them. Without it, `cargo test`
# runs the same tests.
nextest=0
if cargo nextest --version >/dev/null 2>&1; then
  nextest=1
  step "cargo tests" cargo.log bash -c 'cargo nextest run --workspace; rc=$?; cargo test --doc --workspace || rc=1; exit $rc' || status=1
else
  step "cargo tests" cargo.log cargo test --workspace || status=1
fi
# cargo test's result lines (every binary's, or the doc tests' after nextest).
count cargo.log 'test result: [a-zA-Z]+\. [0-9]+ passed; [0-9]+ failed' tally; cargo_counts=$counted
if [ $nextest = 1 ]; then
  # nextest's summary: "403 tests run: 401 passed, 2 failed, 0 skipped" (failures, time-outs
  # and leaks are whatever did not pass).
  read -r n_run n_pass < <(grep -Eo '[0-9]+ tests? run: [0-9]+ passed' "$log/cargo.log" | tail -n 1 | awk '{print $1, $4}')
  passed=$((passed + ${n_pass:-0}))
  failed=$((failed + ${n_run:-0} - ${n_pass:-0}))
  cargo_counts="$(( ${n_pass:-0} + counted_pass )) passed, $(( ${n_run:-0} - ${n_pass:-0} + counted_fail )) failed (${n_run:-no} tests by nextest, $((counted_pass + counted_fail)) doc tests)"
fi
# The binaries under test are target/debug's, as the cargo tests built them for their
# integration tests (a `cargo build --bins` here would build them again with the features of
# a build without dev-dependencies: 50-75 s for nothing); the suite builds no release tree.
for b in quartet quartet-plantsim quartet-fleet; do
  [ -x "target/debug/$b" ] || { echo "!! target/debug/$b was not built by the cargo tests"; status=1; }
done
rc=0
step "cantools cross-check" cantools.log "$QUARTET_PY" tests/python/cantools_crosscheck.py target/debug/quartet || rc=1
script_result $rc; [ $rc = 0 ] || status=1
count cantools.log 'cantools cross-check: [0-9]+ passed, [0-9]+ failed'; cantools_counts=$counted
rc=0
step "demo recording (mcap, analyze)" mcap.log bash scripts/check-demo-recording.sh target/debug/quartet || rc=1
script_result $rc; [ $rc = 0 ] || status=1
rc=0
step "spark (reports agree with DataFusion)" spark.log bash scripts/check-spark.sh target/debug || rc=1
script_result $rc; [ $rc = 0 ] || status=1
rc=0
step "docs (runnable blocks, links)" docs.log bash scripts/check-docs.sh target/debug || rc=1
script_result $rc; [ $rc = 0 ] || status=1
# The rig's systemd units as systemd reads them: clean means not a line of complaint.
if command -v systemd-analyze >/dev/null; then
  rc=0
  step "systemd units" systemd.log bash -c 'out=$(systemd-analyze verify deploy/quartet.service deploy/quartet-can0.service 2>&1); rc=$?; echo "${out:-systemd-analyze verify: clean}"; [ $rc = 0 ] && [ -z "$out" ]' || rc=1
  script_result $rc; [ $rc = 0 ] || status=1
else
  echo; echo "=== systemd units: not run (no systemd-analyze on this host)"
  not_run=$((not_run + 1))
fi
if [ $quick = 1 ]; then
  echo; echo "=== vcan suite: not run (--quick)"
  vcan_summary="not run (--quick)"
else
  step "vcan suite" vcan.log bash tests/vcan/run.sh || status=1
  vcan_line=$(grep -h '^vcan tests: ' "$log/vcan.log" | tail -n 1 || true)
  if grep -q 'vcan: SKIPPED' "$log/vcan.log"; then
    vcan_summary="SKIPPED (see above: what to install, or run as root)"
    not_run=$((not_run + 1))
    skipped=1
  elif [[ "$vcan_line" =~ ([0-9]+)\ passed,\ ([0-9]+)\ failed,\ ([0-9]+)\ not\ run ]]; then
    passed=$((passed + BASH_REMATCH[1]))
    failed=$((failed + BASH_REMATCH[2]))
    not_run=$((not_run + BASH_REMATCH[3]))
    vcan_summary=${vcan_line#vcan tests: }
    check_line vcan.log 'candump/cantools check:'
    check_line vcan.log 'hil candump check:'
    check_line vcan.log 'busload check:'
    check_line vcan.log 'cia402 candump check:'
    check_line vcan.log 'busload check cia402:'
  else
    vcan_summary="no result line (the suite did not get as far as its report)"
    not_run=$((not_run + 1))
  fi
fi

echo
echo "=== summary ($(( $(date +%s) - t_start )) s)"
for i in "${!names[@]}"; do printf '  %-32s %s\n' "${names[$i]}" "${results[$i]}"; done
echo "  cargo tests:           $cargo_counts"
echo "  cantools checks:       $cantools_counts (assertions)"
count mcap.log 'mcap check: [0-9]+ messages; [0-9]+ passed, [0-9]+ failed'; echo "  mcap checks:           $counted (assertions)"
count mcap.log 'analysis check: .*[0-9]+ passed, [0-9]+ failed'; echo "  analysis checks:       $counted (assertions, Python vs quartet analyze)"
count mcap.log 'dataset check: .*[0-9]+ passed, [0-9]+ failed'; echo "  dataset checks:        $counted (assertions, pyarrow reading quartet export's Parquet)"
count mcap.log 'live check: .*[0-9]+ passed, [0-9]+ failed'; echo "  live view checks:      $counted (assertions, a websockets client of the Foxglove protocol)"
count spark.log 'spark check: .*[0-9]+ passed, [0-9]+ failed'; echo "  spark checks:          $counted (assertions, Spark local mode against DataFusion, every report)"
count docs.log 'docs check: .*[0-9]+ passed, [0-9]+ failed'; echo "  docs checks:           $counted (README and docs/: runnable blocks, quoted outputs, links)"
echo "  vcan tests:            $vcan_summary"
[ -n "$vcan_checks" ] && printf '%s' "$vcan_checks" | sed 's/^/  /'
[ $quick = 1 ] || grep -h '^  drill:' "$log/vcan.log" | sed 's/^  /  /' || true
[ "$status" = 0 ] || failed=$((failed > 0 ? failed : 1))
echo "  (the line below counts test cases; each Python check script counts as one)"
echo "all: $passed passed, $failed failed, $not_run not run"
# Something that should have run and did not is a failure; an explained skip is not.
[ "$not_run" = 0 ] || [ $quick = 1 ] || [ "${skipped:-0}" = 1 ] || status=1
exit $status
