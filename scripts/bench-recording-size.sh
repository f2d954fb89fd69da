#!/usr/bin/env bash
# What a recording costs per minute at 1 kHz, by topic: a lockstep demo of each controller
# recorded for --seconds (default 60), and with --wall the same on the wall clock (where
# the frames' times and the loop's timing carry the host's jitter, and a chunk closes every
# 250 ms), each file measured by the Python mcap reader (not our code): MB per minute in all,
# the message index's share, and per topic the messages and their bytes before
# compression. Beside them, the 1 s JSON recordings of main at f082af7 (tests/fixtures/)
# against a 1 s recording of the same demo now: the ratio of the two encodings on the same
# cycles. A benchmark, not a test.
#
#   scripts/bench-recording-size.sh [--seconds 60] [--controllers "gpc psd-projection"] [--wall] [--out DIR]
#
# Leaves in DIR (default target/bench-recording-size/): <controller>.mcap (and
# <controller>-wall.mcap), table.txt.
set -euo pipefail
cd "$(dirname "$0")/.."

seconds=60
controllers="psd psd-projection gpc gpc-incremental"
out=target/bench-recording-size
wall=0
while [ $# -gt 0 ]; do
    case "$1" in
        --wall) wall=1; shift ;;
        --seconds) seconds="$2"; shift 2 ;;
        --controllers) controllers="$2"; shift 2 ;;
        --out) out="$2"; shift 2 ;;
        -h|--help) sed -n '2,15p' "$0" | sed 's/^# \{0,1\}//'; exit 0 ;;
        *) echo "error: unknown argument $1 (see --help)" >&2; exit 2 ;;
    esac
done
source scripts/python-env.sh
cargo build --release -q -p quartet
quartet=target/release/quartet
mkdir -p "$out"
fixtures=tests/fixtures/f082af7
for c in $controllers; do
    rm -f "$out/$c.mcap" "$out/$c-1s.mcap"
    timeout 600 "$quartet" demo --lockstep --controller "$c" --duration "$seconds" --record "$out/$c.mcap" >/dev/null 2>&1 || true  # plain PSD safe-stops at 14.6 s (I²t): measured as far as it ran
    if [ "$wall" = 1 ]; then
        rm -f "$out/$c-wall.mcap"
        echo "== $c: $seconds s on the wall clock" >&2
        timeout $((seconds * 2 + 60)) "$quartet" demo --controller "$c" --duration "$seconds" --record "$out/$c-wall.mcap" >/dev/null 2>&1 || true  # a safe-stop: as far as it ran
    fi
    # The fixtures' demo: 1 s with the fixtures' control configuration.
    timeout 120 "$quartet" demo --lockstep --controller "$c" --duration 1 --config "$fixtures/control.toml" \
        --record "$out/$c-1s.mcap" >/dev/null 2>&1 || true
done
"$QUARTET_PY" - "$out" "$seconds" "$fixtures" "$wall" $controllers <<'PY' | tee "$out/table.txt"
import os, sys
from collections import Counter
from mcap.reader import make_reader

out, seconds, fixtures, wall, controllers = sys.argv[1], float(sys.argv[2]), sys.argv[3], sys.argv[4] == "1", sys.argv[5:]

def measure(path):
    n, raw = Counter(), Counter()
    with open(path, "rb") as f:
        r = make_reader(f)
        for _, ch, m in r.iter_messages(log_time_order=False):
            n[ch.topic] += 1
            raw[ch.topic] += len(m.data)
        s = r.get_summary()
    cycles = n["/control/state"] or 1
    index = sum(c.message_index_length for c in s.chunk_indexes)
    return os.path.getsize(path), cycles, index, n, raw

print(f"{seconds:.0f} s demo at 1 kHz (MB per minute of recorded cycles)")
print(f"{'controller':18}{'clock':>9}{'MB/min':>9}{'index':>9}   per topic with messages: messages per cycle, raw bytes per cycle")
for c in controllers:
    for clock, path in [("lockstep", f"{out}/{c}.mcap")] + ([("wall", f"{out}/{c}-wall.mcap")] if wall else []):
        size, cycles, index, n, raw = measure(path)
        per_min = 60_000 / cycles
        topics = "  ".join(f"{t} {n[t] / cycles:.1f}×{raw[t] / cycles:.0f} B" for t in sorted(n))
        print(f"{c:18}{clock:>9}{size * per_min / 1e6:9.2f}{index * per_min / 1e6:9.2f}   {topics}")
print()
print("the same 1 s demo: JSON (main at f082af7) against now")
print(f"{'controller':18}{'JSON MB':>9}{'now MB':>9}{'ratio':>8}")
for c in controllers:
    old, new = os.path.getsize(f"{fixtures}/demo-{c}.mcap"), os.path.getsize(f"{out}/{c}-1s.mcap")
    print(f"{c:18}{old / 1e6:9.3f}{new / 1e6:9.3f}{new / old:8.3f}")
PY
