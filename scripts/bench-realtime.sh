#!/usr/bin/env bash
# The timing benchmark of issue 13: in one invocation, the host's floor (a bare SCHED_FIFO
# clock_nanosleep loop at the daemon's period and priority, on the CPU the demo's loop uses,
# timing one step of the demo's controller after each wake-up: `quartet doctor --compute`)
# and `quartet demo` on the wall clock, each for the same time, then both
# tables side by side with their ratios. The bare loop brackets the demo (half before, half
# after), because a VM's timing drifts over minutes. A benchmark, not a test: run it on a
# quiet machine.
#
#   scripts/bench-realtime.sh [--seconds 60] [--controller gpc] [--spin-us 0] [--out DIR]
#
# --spin-us N: both loops wake N µs before each period and busy-wait for it (`[loop]
# spin_us`).
#
# Leaves in DIR (default target/bench-realtime/<time>/): bare-{before,after}.json, demo.mcap,
# demo.log (the demo's stderr), analysis/metrics.json, table.txt (what is printed).
set -euo pipefail
cd "$(dirname "$0")/.."

seconds=60
controller=gpc
spin=0
out=""
while [ $# -gt 0 ]; do
    case "$1" in
        --seconds) seconds="$2"; shift 2 ;;
        --controller) controller="$2"; shift 2 ;;
        --spin-us) spin="$2"; shift 2 ;;
        --out) out="$2"; shift 2 ;;
        -h|--help) sed -n '2,13p' "$0" | sed 's/^# \{0,1\}//'; exit 0 ;;
        *) echo "bench-realtime: unknown argument '$1' (see --help)" >&2; exit 2 ;;
    esac
done
case "$seconds" in
    ''|*[!0-9]*) echo "bench-realtime: --seconds must be a whole number of seconds, got '$seconds'" >&2; exit 2 ;;
esac
case "$spin" in
    ''|*[!0-9]*) echo "bench-realtime: --spin-us must be a whole number of µs, got '$spin'" >&2; exit 2 ;;
esac
out="${out:-target/bench-realtime/$(date +%Y%m%dT%H%M%S)}"
if [ -e "$out/demo.mcap" ]; then
    echo "bench-realtime: $out/demo.mcap exists; choose another --out (recordings are never replaced)" >&2
    exit 2
fi
mkdir -p "$out"

cargo build --release -q -p quartet
q=target/release/quartet
cpus=$(nproc)
# The demo pins its loop to the last CPU (the emulated drives to the one before): measure the
# floor where the loop runs.
loop_cpu=$((cpus - 1))

half=$(( (seconds + 1) / 2 ))
# One configuration for both: the doctor's compute floor steps the demo's controller.
printf 'controller = "%s"\n[loop]\nspin_us = %s\n' "$controller" "$spin" >"$out/bench.toml"
bare() {
    echo "bench-realtime: bare loop on CPU $loop_cpu for ${half} s ($1; quartet doctor)" >&2
    set +e
    $q doctor --config "$out/bench.toml" --compute --seconds "$half" --cpu "$loop_cpu" --json >"$out/bare-$1.json"
    local rc=$?
    set -e
    if [ $rc -gt 1 ]; then
        echo "bench-realtime: quartet doctor failed (exit $rc)" >&2
        exit 1
    fi
}
bare before
echo "bench-realtime: quartet demo --controller $controller for ${seconds} s on the wall clock" >&2
set +e
$q demo --config "$out/bench.toml" --duration "$seconds" --record "$out/demo.mcap" 2>"$out/demo.log"
demo_rc=$?
set -e
bare after

echo "bench-realtime: analysing the recording" >&2
$q analyze "$out/demo.mcap" --format json --no-figures --out "$out/analysis" >/dev/null

python3 - "$out" "$demo_rc" "$controller" "$spin" <<'EOF' | tee "$out/table.txt"
import json, re, sys
out, demo_rc, controller, spin = sys.argv[1], int(sys.argv[2]), sys.argv[3], int(sys.argv[4])
before = json.load(open(f"{out}/bare-before.json"))["timer"]
after = json.load(open(f"{out}/bare-after.json"))["timer"]
t = before
m = json.load(open(f"{out}/analysis/metrics.json"))
timing = m["timing"]
log = open(f"{out}/demo.log", encoding="utf-8", errors="replace").read()
summ = m.get("daemon_summary") or {}

def ratio(a, b):
    return f"{a / b:.2f}" if b > 0 else "-"

keys = ["p50_us", "p99_us", "p999_us", "max_us"]
print(f"timing benchmark: demo {t['seconds'] * 2:.0f} s between two bare loops of {t['seconds']:.0f} s, "
      f"period {t['period_us']:.0f} µs, SCHED_FIFO {t['priority']}, loop CPU {t['cpu']}"
      + (f", both loops spinning the last {spin} µs before each period" if spin else ""))
print(f"{'µs':<30}{'p50':>9}{'p99':>9}{'p99.9':>9}{'max':>9}")
floor = [(before[k] + after[k]) / 2 for k in keys]
rows = [("bare loop before", [before[k] for k in keys]),
        ("bare loop after", [after[k] for k in keys]),
        ("bare loop (mean of the two)", floor)]
late = timing["lateness_us"]
demo = [late["p50"], late["p99"], late["p999"], late["max"]]
rows.append(("demo loop", demo))
print("wake-up lateness")
for name, v in rows:
    print(f"  {name:<28}" + "".join(f"{x:>9.1f}" for x in v))
print(f"  {'ratio demo / bare':<28}" + "".join(f"{ratio(a, b):>9}" for a, b in zip(demo, floor)))
c = timing["compute_us"]
fb = json.load(open(f"{out}/bare-before.json"))["compute"]
fa = json.load(open(f"{out}/bare-after.json"))["compute"]
step = [(fb[k] + fa[k]) / 2 for k in keys]
dc = [c['p50'], c['p99'], c['p999'], c['max']]
print(f"compute ({fb['what']} after each wake-up of the bare loop; the demo's wake→send)")
for name, v in [("bare step before", [fb[k] for k in keys]), ("bare step after", [fa[k] for k in keys]),
                ("bare step (mean of the two)", step), ("demo loop", dc)]:
    print(f"  {name:<28}" + "".join(f"{x:>9.1f}" for x in v))
print(f"  {'ratio demo / bare':<28}" + "".join(f"{ratio(a, b):>9}" for a, b in zip(dc, step)))
d = re.search(r"drives' answer lateness \(µs\): p50 ([\d.]+)  p99 ([\d.]+)  p99.9 ([\d.]+)  max ([\d.]+)  \((\d+) later", log)
if d:
    print(f"{'drives: answer lateness':<30}" + "".join(f"{float(x):>9.1f}" for x in d.groups()[:4]))
print()
for name, b in [("before", before), ("after", after)]:
    print(f"bare loop {name}: {b['late_periods']} wake-ups later than a period in {b['wakeups']} "
          f"(in {len(b['stall_seconds'])} of its {b['seconds']:.0f} seconds)")
missing = summ.get("feedback_missing", [0, 0, 0, 0])
after = summ.get("feedback_missing_after_stall", [0, 0, 0, 0])
other = [a - b for a, b in zip(missing, after)]
print(f"demo: {summ.get('cycles', 0)} cycles, {timing['overruns']} overruns; answers missing per drive "
      f"{missing}, of which after a late loop {after}, otherwise {other}")
# Every answer the drives owed (one per command frame: the native wire's CurrentCommand, the
# CiA 402 wire's SYNC) against those received, from the recording's frame table: a missing
# answer that is not lost came after the loop's next wake-up (the drives were late).
bus_ids = {(r["dir"], r["id"]): r["frames"] for r in m["bus"]["ids"]}
owed = bus_ids.get(("tx", 0x100), bus_ids.get(("tx", 0x80), 0))
received = [bus_ids.get(("rx", 0x181 + i), 0) for i in range(4)]
lost = [max(owed - r, 0) for r in received]
print(f"demo: answers owed per drive {owed}, received {received}: not received {lost} (the answers "
      "to the last commands come after the loop's end if the drives were late then); every other "
      "missing answer came late, after the loop's next wake-up")
print(f"demo: {summ.get('stalls', 0)} stalls of the host longer than a period "
      f"(longest {summ.get('longest_stall_us', 0) / 1000:.1f} ms)")
if d:
    print(f"drives: {d.group(5)} answers sent later than a period after falling due "
          "(a stall of the drives' CPU: their cycle's answers miss with the loop on time)")
end = f"{summ.get('state', '?')}: {summ.get('reason', '?')}"
print(f"demo: ended {end} (exit {demo_rc})")
print()
verdicts = [
    ("demo completed without safe-stop", demo_rc == 0 and summ.get("state") == "stopped"),
    ("loop lateness p99 within 1.2x of the bare loop's", late["p99"] <= 1.2 * floor[1]),
    ("loop lateness p99.9 within 1.2x of the bare loop's", late["p999"] <= 1.2 * floor[2]),
    ("no answer missing but after a late loop", sum(other) == 0),
    ("  (every missing answer came, late)", sum(lost) == 0),
]
if d:
    # The drives' CPU is not the bare loop's: its stalls show in the drives' own lateness.
    verdicts.append(("  (the drives' CPU never stalled longer than a period)", int(d.group(5)) == 0))
verdicts.append(("compute p99.9 within 1.2x of the bare step's", c["p999"] <= 1.2 * step[2]))
if controller.startswith("gpc"):
    verdicts.append(("compute p99.9 <= 100 µs", c["p999"] <= 100.0))
    verdicts.append(("  (the bare step's own p99.9 <= 100 µs on this host)", step[2] <= 100.0))
for name, ok in verdicts:
    print(f"  {'yes' if ok else 'NO ':<4} {name}")
EOF
echo "bench-realtime: results in $out" >&2
