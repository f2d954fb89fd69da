#!/usr/bin/env python3
"""Independent decoding of the HIL runs: `candump -L` recorded each run's whole interface
while quartet-plantsim and quartet run talked over it. Every captured frame must decode with
cantools against dbc/quartet.dbc; CRCs (independent reference) and alive counters (one step
per frame and identifier, within a run) must check out (a sender restarted for the next run begins again at 0); and each run's MCAP file (Python
mcap reader, not our code) must hold exactly the frames the capture shows, in the same
order, with the decoded currents and encoder counts equal to what the daemon recorded, and
(recordings since 2026-12-18) each frame's recorded time the capture's: a received frame's
is the kernel's receive timestamp, the one candump prints (to its µs), a sent frame's the
cycle's planned wake-up, before the capture saw it go out.

Usage: check_hil_candump.py CANDUMP_LOG:RUN.mcap...   (the capture of each run's interface)
Prints 'hil candump check: N frames, R runs; P passed, F failed'."""
import struct
import sys
from collections import defaultdict
from pathlib import Path

import cantools
import recording
from tally import Tally
import candump_log
from e2e_ref import crc_byte_of, frame_crc

DBC = Path(__file__).resolve().parents[2] / "dbc" / "quartet.dbc"
RESTART_PAUSE_S = 0.05  # a sender's pause before its counters may start again at 0
# A received frame's recorded time against candump's: the same kernel stamp, ours moved onto
# CLOCK_MONOTONIC by a bracketed clock offset. The emulated VM preempts now and then even
# the best of its brackets: 99 % within RX_P99_US, every one within a period (a frame put
# in the wrong cycle would be that far off).
RX_P99_US = 100.0
RX_TIME_US = 1000.0
times = {"rx": [], "tx": []}  # |recorded - captured| of received frames, captured - planned of sent ones (µs)


def f32(v):
    """v rounded to single precision, as a protobuf float field holds it."""
    return struct.unpack("<f", struct.pack("<f", v))[0]


def check_run(check, by_id, capture, path):
    """One run: its capture decoded and checked, its recording against the capture.
    Returns (frames captured, sender restarts)."""
    frames = candump_log.frames(capture)  # (t, id, data)
    check(len(frames) > 1000, f"{capture}: {len(frames)} frames captured")
    # Decoding, CRC, counters. A sender that restarts (a new process: the next run) starts
    # its counters at 0 after a pause of its traffic; anything else must step by one.
    last, last_t, restarts = {}, {}, 0
    for t, fid, data in frames:
        msg = by_id.get(fid)
        if msg is None:
            check(False, f"unknown id {fid:#x}")
            continue
        try:
            sig = msg.decode(data, decode_choices=False)
            check(True, "")
        except Exception as e:  # noqa: BLE001
            check(False, f"{fid:#x} {data.hex()}: {e}")
            continue
        cb = crc_byte_of(msg)
        check(frame_crc(fid, data, cb) == data[cb], f"CRC of {fid:#x} {data.hex()}")
        c = sig["AliveCounter"]
        if fid in last and c != (last[fid] + 1) % 16:
            restart = c == 0 and t - last_t[fid] > RESTART_PAUSE_S
            restarts += restart
            check(restart, f"{capture}: counter of {fid:#x}: {last[fid]} -> {c} at {t}")
        last[fid], last_t[fid] = c, t
    per_id, per_id_t = defaultdict(list), defaultdict(list)
    for t, fid, data in frames:
        per_id[fid].append(data)
        per_id_t[fid].append(t)
    # The recording against the capture.
    rec = defaultdict(list)  # id -> [(k, data)]
    rec_t = defaultdict(list)  # id -> [(direction, CLOCK_REALTIME ns)] where the layout gives it
    fb, st, protobuf = {}, {}, False
    with open(path, "rb") as f:
        rd = recording.reader(f)
        offset = recording.monotonic_offset(rd)
        for _, ch, _, d in recording.messages(rd, per_amp=recording.torque_per_amp(rd), offset=offset,
                                              log_time_order=False):
            if ch.topic in ("/can/rx", "/can/tx"):
                rec[d["id"]].append((d["k"], bytes.fromhex(d["data"])))
                if offset is not None:
                    rec_t[d["id"]].append((ch.topic[-2:], d["t_ns"] + offset))
            elif ch.topic == "/drive/feedback":
                fb[d["k"]] = d["drives"]
                protobuf = ch.message_encoding == "protobuf"
            elif ch.topic == "/control/state":
                st[d["k"]] = d
    name = Path(path).name
    for fid, seq in rec.items():
        cap = per_id.get(fid, [])
        payloads = [p for _, p in seq]
        starts = [i for i in range(len(cap)) if cap[i] == payloads[0]]
        at = next((i for i in starts if cap[i:i + len(payloads)] == payloads), None)
        check(at is not None, f"{name}: the {len(payloads)} frames of {fid:#x} are a contiguous run of the capture")
        if at is None or not rec_t[fid]:
            continue
        # The recorded times against the capture's, frame by frame (µs).
        for (dr, t_rec), t_cap in zip(rec_t[fid], per_id_t[fid][at:]):
            d_us = t_cap * 1e6 - t_rec * 1e-3
            if dr == "rx":
                # The same kernel timestamp: candump's truncated to the µs, ours moved onto
                # CLOCK_MONOTONIC and back by offsets measured apart.
                check(abs(d_us) <= RX_TIME_US, f"{name} {fid:#x}: received at {t_cap:.6f}, recorded {d_us:+.1f} µs off")
                times["rx"].append(abs(d_us))
            else:
                check(d_us >= -RX_TIME_US, f"{name} {fid:#x}: sent at {t_cap:.6f}, {-d_us:.1f} µs before its cycle's wake-up")
                times["tx"].append(d_us)
    for n in range(1, 5):
        for k, data in rec.get(0x180 + n, []):
            sig = by_id[0x180 + n].decode(data, decode_choices=False)
            d = fb.get(k, [None] * 4)[n - 1]
            if d is None:
                continue
            # The recording's precision: a double in JSON, a float in protobuf (rounded once),
            # since 2026-12-18 mA, the wire's 5 mA steps exact.
            if "current_ma" in d:
                check(d["current_ma"] == round(sig["MotorCurrent"] * 1000),
                      f"{name} k={k} drive {n}: current {sig['MotorCurrent']} vs recorded {d['current_ma']} mA")
            else:
                want = f32(sig["MotorCurrent"]) if protobuf else sig["MotorCurrent"]
                check(abs(want - d["current_a"]) < 1e-12,
                      f"{name} k={k} drive {n}: current {sig['MotorCurrent']} vs recorded {d['current_a']}")
            # On the wire modulo 2^20; protobuf records only the unwrapped counts.
            raw = d.get("counts_raw", d["counts"] & 0xFFFFF)
            check(sig["EncoderCounts"] == raw,
                  f"{name} k={k} drive {n}: counts {sig['EncoderCounts']} vs recorded {raw}")
    for k, data in rec.get(0x100, []):
        s = st.get(k)
        if s is None:
            continue
        sig = by_id[0x100].decode(data, decode_choices=False)
        for n in range(1, 5):
            # Half the wire's 5 mA step, and since 2026-12-18 the recorded torque's 16
            # significant bits (2^-16 of the current).
            check(abs(sig[f"CurrentSetpoint{n}"] - s["i_cmd_a"][n - 1]) <= 0.0025 + 1e-9 + 2**-16 * abs(s["i_cmd_a"][n - 1]),
                  f"{name} k={k}: setpoint {n} {sig[f'CurrentSetpoint{n}']} vs commanded {s['i_cmd_a'][n - 1]}")
    return len(frames), restarts


def main():
    db = cantools.database.load_file(str(DBC), strict=True)
    by_id = {m.frame_id: m for m in db.messages}
    check = Tally()

    total, restarts = 0, 0
    pairs = sys.argv[1:]
    check(len(pairs) > 0 and all(":" in p for p in pairs), f"CAPTURE:RUN.mcap pairs: {pairs}")
    for pair in pairs:
        capture, path = pair.split(":", 1)
        n, r = check_run(check, by_id, capture, path)
        total, restarts = total + n, restarts + r
    if times["rx"]:
        rx, tx = sorted(times["rx"]), sorted(times["tx"])
        p99 = rx[min(len(rx) - 1, int(0.99 * len(rx)))]
        check(p99 <= RX_P99_US, f"received frames' times against candump's: p99 {p99:.1f} µs")
        print(f"frame times against candump: received {len(rx)}, |difference| p50 {rx[len(rx) // 2]:.1f} "
              f"max {rx[-1]:.1f} µs; sent {len(tx)}, after the planned wake-up p50 {tx[len(tx) // 2]:.0f} "
              f"max {tx[-1]:.0f} µs")
    check(bool(times["rx"]), "the recordings' frame times were compared with the capture's")
    check.finish(f"hil candump check: {total} frames, {len(pairs)} runs ({restarts} sender restarts)")


if __name__ == "__main__":
    main()
