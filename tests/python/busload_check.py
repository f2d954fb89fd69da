#!/usr/bin/env python3
"""Bus load measured by can-utils against `quartet dbc busload`: the frames of a HIL run
(from its `candump -L` capture; lockstep, so re-timed to the 1 ms cycle they stand for:
each CurrentCommand opens a cycle, the frames after it keep their order 20 µs apart) are
played onto an interface by `canplayer` while `canbusload IFACE@1000000` (worst-case
bit-stuffing, like quartet's figure) counts. Its bit count over the replay, per the cycles'
nominal time, must agree with quartet's worst case within 5 percentage points.

With PROFILE cia402 the capture is of a CiA 402 run: its cycles open with the RPDO
TargetTorques (0x200, then SYNC and the TPDOs), and the figure is `quartet dbc --profile
cia402 busload`'s.

Usage: busload_check.py CAPTURE IFACE QUARTET_BIN OUT_DIR [PROFILE]
Prints 'busload check: canbusload X %, quartet dbc busload Y %; P passed, F failed'."""
import re
import subprocess
import sys
import time
from pathlib import Path

import candump_log

CYCLES = 2500  # of a 3 s HIL run's ~3100


def main():
    capture, iface, quartet, out = sys.argv[1], sys.argv[2], sys.argv[3], Path(sys.argv[4])
    profile = sys.argv[5] if len(sys.argv) > 5 else "quartet"
    opener = {"quartet": "100#", "cia402": "200#"}[profile]
    frames = candump_log.entries(capture)
    # The capture is of one interface that carried one run of the daemon (its counters are
    # checked contiguous by check_hil_candump.py): every cycle from its first command on.
    # No split at pauses of the traffic: on the emulated CPU a lockstep run stalls for
    # 0.3 s and more now and then without a cycle lost (a split there once left 2380).
    cycles = []
    for _, f in frames:
        if f.startswith(opener):
            cycles.append([f])
        elif cycles:
            cycles[-1].append(f)
    assert len(cycles) >= CYCLES + 200, f"only {len(cycles)} cycles in the run"
    body = cycles[100:100 + CYCLES]
    log = out / f"busload-replay-{profile}.log"
    with open(log, "w") as f:
        for k, cyc in enumerate(body):
            for j, fr in enumerate(cyc):
                f.write(f"({1000 + k * 1e-3 + j * 20e-6:.6f}) {iface} {fr}\n")
    load = subprocess.Popen(["canbusload", f"{iface}@1000000"], stdout=subprocess.PIPE, text=True)
    time.sleep(1.0)
    subprocess.run(["canplayer", "-I", str(log)], check=True, timeout=60)
    time.sleep(1.2)
    load.terminate()
    text = load.communicate(timeout=10)[0]
    rows = [(int(m.group(1)), int(m.group(2))) for m in
            re.finditer(rf"{iface}@1000000\s+\d+\s+(\d+)\s+\d+\s+(\d+)%", text)]
    readings = [pct for _, pct in rows]
    # canbusload's bit count over the whole replay, divided by the 1 ms cycles it stands
    # for: independent of where its one-second intervals fall and of the player's jitter.
    measured = sum(bits for bits, _ in rows) / (CYCLES * 1e-3 * 1_000_000) * 100
    table = subprocess.run([quartet, "dbc", "--profile", profile, "busload"], capture_output=True,
                           text=True, check=True, timeout=60).stdout
    total = next(l for l in table.splitlines() if l.startswith("Total"))
    worst = float(re.search(r"([0-9.]+) %", total).group(1))
    ok = abs(measured - worst) <= 5.0
    print(f"canbusload per-second readings (%): {readings}")
    print(f"busload check{'' if profile == 'quartet' else ' ' + profile}: canbusload {measured:.2f} % "
          f"(its bit count over {CYCLES} cycles replayed at 1 kHz), "
          f"quartet dbc busload {worst:.2f} %; {int(ok)} passed, {int(not ok)} failed")
    sys.exit(0 if ok else 1)


if __name__ == "__main__":
    try:
        main()
    except (AssertionError, subprocess.SubprocessError) as e:
        label = "busload check" + ("" if len(sys.argv) <= 5 else f" {sys.argv[5]}")
        print(f"{label}: {type(e).__name__}: {e}; 0 passed, 1 failed")
        sys.exit(1)
