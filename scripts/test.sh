#!/usr/bin/env bash
# The one test command: everything the project tests, on a fresh machine.
#   formatting and lints, every cargo test (unit, property, integration, doc),
#   the cantools cross-check of the DBC codec, and the vcan suite on real SocketCAN
#   (inside a virtme-ng VM where the host kernel has none).
# Installs what it needs (Python packages into target/pyenv; as root, the VM's Debian
# packages). Ends with one line 'N passed, M failed'.
set -euo pipefail
cd "$(dirname "$0")/.."
t_start=$(date +%s)
log=target/test-logs
mkdir -p "$log"
source scripts/python-env.sh

declare -a names results
passed=0
failed=0
step() { # step NAME LOGFILE COMMAND...
  local name=$1 file=$2
  shift 2
  local t0=$(date +%s)
  echo
  echo "=== $name"
  set +e
  "$@" 2>&1 | tee "$log/$file"
  local rc=${PIPESTATUS[0]}
  set -e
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
  counted="$p passed, $f failed"
}
script_result() { # a Python check script counts as one test on the final line
  if [ "$1" = 0 ]; then passed=$((passed + 1)); else failed=$((failed + 1)); fi
}

status=0
step "rustfmt" fmt.log cargo fmt --all -- --check || status=1
step "clippy" clippy.log cargo clippy -q --workspace --all-targets --features quartet-tests/vcan -- -D warnings || status=1
step "cargo tests" cargo.log cargo test --workspace || status=1
count cargo.log 'test result: [a-zA-Z]+\. [0-9]+ passed; [0-9]+ failed' tally; cargo_counts=$counted
cargo build -q -p quartet
rc=0
step "cantools cross-check" cantools.log "$QUARTET_PY" tests/python/cantools_crosscheck.py target/debug/quartet || rc=1
script_result $rc; [ $rc = 0 ] || status=1
count cantools.log 'cantools cross-check: [0-9]+ passed, [0-9]+ failed'; cantools_counts=$counted
cargo build -q --release -p quartet
pandas_example() { # the README's pandas example prints the RMS error analyze computed
  local line want
  line=$("$QUARTET_PY" docs/examples/read_recording.py "$1") || return 1
  want=$("$QUARTET_PY" -c 'import json,sys; print("%.4f" % json.load(open(sys.argv[1]))["tracking"]["position_mm"]["rms"])' "$2")
  echo "pandas example: $line"
  [[ "$line" == *"RMS error $want mm"* ]] || { echo "pandas example: expected RMS error $want mm"; return 1; }
}
mcap_check() {
  local rec=target/test-logs/demo.mcap out=target/test-logs/demo.analysis
  ./target/release/quartet demo --lockstep --duration 3 --record "$rec" &&
    "$QUARTET_PY" tests/python/check_mcap.py "$rec" &&
    "$(dirname "$QUARTET_PY")/pymcap-cli" doctor "$rec" | tail -n 2 &&
    ./target/release/quartet analyze "$rec" --out "$out" &&
    "$QUARTET_PY" tests/python/check_analysis.py "$rec" "$out/metrics.json" &&
    pandas_example "$rec" "$out/metrics.json"
}
rc=0
step "demo recording (mcap, analyze)" mcap.log mcap_check || rc=1
script_result $rc; [ $rc = 0 ] || status=1
step "vcan suite" vcan.log bash tests/vcan/run.sh || status=1
count vcan.log 'test result: [a-zA-Z]+\. [0-9]+ passed; [0-9]+ failed' tally; vcan_counts=$counted
count vcan.log 'candump/cantools check: [0-9]+ frames; [0-9]+ passed, [0-9]+ failed'; candump_counts=$counted
count vcan.log 'hil candump check: .*[0-9]+ passed, [0-9]+ failed'; hil_counts=$counted
grep -q 'hil candump check:' "$log/vcan.log" && script_result "$(grep -q 'hil candump check: .* 0 failed' "$log/vcan.log" && echo 0 || echo 1)"
grep -q 'busload check:' "$log/vcan.log" && script_result "$(grep -q 'busload check: .* 0 failed' "$log/vcan.log" && echo 0 || echo 1)"
grep -q 'candump/cantools check:' "$log/vcan.log" && script_result "$(grep -q 'candump/cantools check: .* 0 failed' "$log/vcan.log" && echo 0 || echo 1)"

echo
echo "=== summary ($(( $(date +%s) - t_start )) s)"
for i in "${!names[@]}"; do printf '  %-32s %s\n' "${names[$i]}" "${results[$i]}"; done
echo "  cargo tests:           $cargo_counts"
echo "  cantools checks:       $cantools_counts (assertions)"
echo "  vcan tests:            $vcan_counts$(grep -q 'vcan: SKIPPED' "$log/vcan.log" && echo '  (SKIPPED: see above)')"
echo "  candump checks:        $candump_counts (assertions)"
echo "  HIL candump vs MCAP:   $hil_counts (assertions)"
grep -ho 'busload check: .*' "$log/vcan.log" | sed 's/^/  /' || true
grep -h '^  drill:' "$log/vcan.log" | sed 's/^  /  /' || true
count mcap.log 'mcap check: [0-9]+ messages; [0-9]+ passed, [0-9]+ failed'; echo "  mcap checks:           $counted (assertions)"
count mcap.log 'analysis check: .*[0-9]+ passed, [0-9]+ failed'; echo "  analysis checks:       $counted (assertions, Python vs quartet analyze)"
[ "$status" = 0 ] || failed=$((failed > 0 ? failed : 1))
echo "  (the line below counts test cases; each Python check script counts as one)"
echo "all: $passed passed, $failed failed"
exit $status
