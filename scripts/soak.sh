#!/usr/bin/env bash
# Soak: `quartet demo --lockstep` for MINUTES simulated minutes (default 30) with
# recording, the daemon's resident memory sampled every 10 s of wall time. Prints one line
# per sample (wall time, simulated time, RSS, anonymous RSS, recording size) and then the
# growth after warm-up (the first sample 30 s in) against the bound; exit 1 if anonymous
# memory grew more than BOUND_MB (default 8) after warm-up, or if the run failed.
# The recording goes to target/soak/ and is removed at the end unless KEEP=1.
#
# Usage: scripts/soak.sh [MINUTES] [CONTROLLER]     (controller default: gpc)
set -euo pipefail
cd "$(dirname "$0")/.."
case "${1:-}" in
  -h | --help) sed -n '2,9p' "$0" | sed 's/^# \{0,1\}//'; exit 0 ;;
esac
minutes=${1:-30}
controller=${2:-gpc}
bound_mb=${BOUND_MB:-8}
[[ "$minutes" =~ ^[0-9]+$ ]] && [ "$minutes" -gt 0 ] \
  || { echo "error: MINUTES must be a positive whole number, got '$minutes'" >&2; exit 2; }
cargo build -q --release -p quartet
dir=target/soak
mkdir -p "$dir"
rec=$dir/soak-$(date +%Y%m%dT%H%M%S).mcap
err=$dir/stderr.log
target/release/quartet demo --lockstep --controller "$controller" \
  --duration $((minutes * 60)) --record "$rec" 2>"$err" >"$dir/stdout.log" &
pid=$!
trap 'kill "$pid" 2>/dev/null || true' EXIT INT TERM
kb() { awk -v k="$1:" '$1 == k {print $2}' "/proc/$pid/status" 2>/dev/null || true; }
printf '%8s %10s %10s %10s %12s\n' wall_s sim_s rss_MB anon_MB recording_MB
t0=$(date +%s)
warm=""
max_anon=0
while kill -0 "$pid" 2>/dev/null; do
  sleep 10
  rss=$(kb VmRSS)
  anon=$(kb RssAnon)
  [ -n "$rss" ] || break
  wall=$(($(date +%s) - t0))
  sim=$(tr '\r' '\n' <"$err" | grep -Eo 't = +[0-9.]+ s' | tail -n 1 | grep -Eo '[0-9.]+' || echo 0)
  size=$(stat -c %s "$rec" 2>/dev/null || echo 0)
  printf '%8d %10s %10.1f %10.1f %12.1f\n' "$wall" "$sim" "$(echo "$rss/1024" | bc -l)" \
    "$(echo "$anon/1024" | bc -l)" "$(echo "$size/1048576" | bc -l)"
  if [ -z "$warm" ] && [ "$wall" -ge 30 ]; then warm=$anon; fi
  [ -n "$warm" ] && [ "$anon" -gt "$max_anon" ] && max_anon=$anon
done
set +e
wait "$pid"
rc=$?
set -e
trap - EXIT INT TERM
tail -n 12 "$dir/stdout.log" "$err" | tr '\r' '\n' | grep -v '^$' | tail -n 14
status=0
[ "$rc" = 0 ] || { echo "soak: the demo exited $rc"; status=1; }
if [ -z "$warm" ]; then
  echo "soak: the run ended before warm-up (30 s): no growth measured"
  status=1
else
  growth=$(( (max_anon - warm) / 1024 ))
  rec_mb=$(( $(stat -c %s "$rec" 2>/dev/null || echo 0) / 1048576 ))
  echo "soak: ${minutes} simulated min of $controller; anonymous memory $((warm / 1024)) MB at warm-up, at most $((max_anon / 1024)) MB after: growth $growth MB (bound $bound_mb MB) while $rec_mb MB were recorded"
  echo "soak: (the MCAP writer keeps one chunk index per 256 KiB chunk for the file's summary, ~1 KB each: what grows; without --record nothing does)"
  [ "$growth" -le "$bound_mb" ] || status=1
fi
[ "${KEEP:-0}" = 1 ] && echo "soak: recording kept: $rec" || rm -f "$rec"
exit $status
