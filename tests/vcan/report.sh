#!/usr/bin/env bash
# The vcan suite's results from what inside.sh left in OUT_DIR: one line per planned test
# (ok, FAILED, TIMEOUT, or not run), then the checks of the captures that need only the
# files (each within its deadline), then the lines test.sh counts:
#   vcan tests: P passed, F failed, N not run (of M)
#   <check>: ... P passed, F failed       or       <check>: not run (why)
# Exit 0 only if every planned test and every check ran and passed.
# Usage: report.sh OUT_DIR PYTHON
set -uo pipefail
out=$1
py=$2
root=$(cd "$(dirname "$0")/../.." && pwd)
rc=0
planned=0 passed=0 failed=0 notrun=0
echo "== vcan: results"
if [ -s "$out/plan.tsv" ]; then
  while IFS=$'\t' read -r _ name; do
    planned=$((planned + 1))
    line=$(awk -F'\t' -v n="$name" '$1 == n' "$out/results.tsv" 2>/dev/null | tail -n 1)
    if [ -n "$line" ]; then
      status=$(cut -f2 <<< "$line")
      secs=$(cut -f3 <<< "$line")
      printf '  %-66s %s in %s s\n' "$name" "$status" "$secs"
      if [ "$status" = ok ]; then passed=$((passed + 1)); else failed=$((failed + 1)); fi
    elif [ -e "$out/running/$name" ]; then
      printf '  %-66s RUNNING when the VM stopped (started %s s before)\n' "$name" \
        $(( $(date +%s) - $(stat -c %Y "$out/running/$name") ))
      failed=$((failed + 1))
    else
      printf '  %-66s not run\n' "$name"
      notrun=$((notrun + 1))
    fi
  done < "$out/plan.tsv"
else
  echo "  no plan: the VM did not get as far as listing the tests"
fi
[ "$planned" -gt 0 ] && [ "$failed" = 0 ] && [ "$notrun" = 0 ] || rc=1

# The checks that need only the captured files.
check() { # check NAME LOGFILE COMMAND... (skipped with 'not run' if an input is missing)
  local name=$1 file=$2
  shift 2
  timeout -k 5 600 "$@" > "$out/$file" 2>&1
  local r=$?
  cat "$out/$file"
  [ $r = 124 ] && echo "$name: timed out after 600 s; 0 passed, 1 failed"
  [ $r = 0 ] || rc=1
}
hil_pairs=()
for c in psd-projection gpc gpc-incremental; do
  [ -s "$out/candump-hil-$c.log" ] && [ -s "$out/hil-$c.mcap" ] && hil_pairs+=("$out/candump-hil-$c.log:$out/hil-$c.mcap")
done
if [ -s "$out/candump.log" ] && [ -s "$out/sent.jsonl" ]; then
  check "candump/cantools check" candump-check.log "$py" "$root/tests/python/check_candump.py" "$out/candump.log" "$out/sent.jsonl"
else
  echo "candump/cantools check: not run (no capture of vcan0 or no sent.jsonl)"; rc=1
fi
if [ ${#hil_pairs[@]} = 3 ]; then
  check "hil candump check" hil-candump-check.log "$py" "$root/tests/python/check_hil_candump.py" "${hil_pairs[@]}"
else
  echo "hil candump check: not run (${#hil_pairs[@]} of 3 HIL runs have a capture and a recording)"; rc=1
fi
if [ -s "$out/candump-hil-cia402-gpc.log" ] && [ -s "$out/hil-cia402-gpc.mcap" ]; then
  check "cia402 candump check" cia402-candump-check.log "$py" "$root/tests/python/check_cia402_candump.py" \
    "$out/candump-hil-cia402-gpc.log" "$out/hil-cia402-gpc.mcap"
else
  echo "cia402 candump check: not run (no capture or no recording of the CiA 402 HIL run)"; rc=1
fi
if [ -s "$out/busload-cia402-check.log" ]; then
  grep '^busload check cia402:' "$out/busload-cia402-check.log" || echo "busload check cia402: no result line; 0 passed, 1 failed"
  grep -q '^busload check cia402: .* 0 failed' "$out/busload-cia402-check.log" || rc=1
else
  echo "busload check cia402: not run (the VM did not get to it)"; rc=1
fi
if [ -s "$out/busload-check.log" ]; then
  grep '^busload check:' "$out/busload-check.log" || echo "busload check: no result line; 0 passed, 1 failed"
  grep -q '^busload check: .* 0 failed' "$out/busload-check.log" || rc=1
else
  echo "busload check: not run (the VM did not get to it)"; rc=1
fi
echo "== drills (measured figures)"
# (a drill's first line follows the harness's "test NAME ... " on the same line)
grep -ho 'drill: .*' "$out"/tests/*.log 2>/dev/null | sed 's/^/  /'
echo "vcan tests: $passed passed, $failed failed, $notrun not run (of $planned)"
exit $rc
