#!/usr/bin/env python3
"""Cross-checks quartet's DBC codec against cantools, an independent DBC implementation.

1. cantools -> Rust: random physical values encoded by cantools (CRC by an independent Python
   implementation) decode identically with `quartet dbc decode`.
2. Rust -> cantools: random (off-grid) physical values encoded by `quartet dbc encode` decode
   with cantools to the nearest raw step, byte-identical to cantools' own encoding.
3. Bus load: `quartet dbc busload --json` equals the load computed from the DBC by cantools.

Both wire protocols: quartet.dbc (E2E-protected) and cia402.dbc (`--profile cia402`, CANopen:
no CRC, worst-case load at most 66 %).

Usage: cantools_crosscheck.py QUARTET_BINARY [N_PER_MESSAGE]
Prints 'N passed, M failed' and exits non-zero on any failure.
"""
import json
import math
import random
import subprocess
import sys
from pathlib import Path

import cantools

from e2e_ref import crc_byte_of, frame_crc

ROOT = Path(__file__).resolve().parents[2]
# (DBC file, --profile, worst-case bus load limit in %)
PROFILES = [("quartet.dbc", "quartet", 70.0), ("cia402.dbc", "cia402", 66.0)]

passed = 0
failed = 0


def check(cond, what):
    global passed, failed
    if cond:
        passed += 1
    else:
        failed += 1
        print(f"FAIL: {what}", file=sys.stderr)


def raw_limits(sig):
    if sig.is_signed:
        lo, hi = -(1 << (sig.length - 1)), (1 << (sig.length - 1)) - 1
    else:
        lo, hi = 0, (1 << sig.length) - 1
    if sig.minimum is not None:
        lo = max(lo, math.ceil(round((sig.minimum - sig.offset) / sig.scale, 6)))
    if sig.maximum is not None:
        hi = min(hi, math.floor(round((sig.maximum - sig.offset) / sig.scale, 6)))
    return lo, hi


def has_crc(db_msg):
    return any(s.name == "Crc" for s in db_msg.signals)


def seal(db_msg, values):
    """cantools encodes; the CRC (if the message has one) is computed by the independent
    reference and filled in."""
    if not has_crc(db_msg):
        return bytes(db_msg.encode(values, scaling=True, strict=True))
    values = dict(values, Crc=0)
    data = bytearray(db_msg.encode(values, scaling=True, strict=True))
    cb = crc_byte_of(db_msg)
    data[cb] = frame_crc(db_msg.frame_id, data, cb)
    return bytes(data)


def close(a, b, scale):
    return abs(a - b) <= abs(scale) * 1e-6


def cantools_to_rust(db, quartet, profile, rng, n):
    frames, expected = [], []
    for msg in db.messages:
        for k in range(n):
            values = {}
            for sig in msg.signals:
                if sig.name == "Crc":
                    continue
                lo, hi = raw_limits(sig)
                raw = [lo, hi, min(max(0, lo), hi)][k] if k < 3 else rng.randint(lo, hi)
                values[sig.name] = raw * sig.scale + sig.offset
            data = seal(msg, values)
            frames.append(f"{msg.frame_id:03X}#{data.hex().upper()}")
            expected.append((msg, data))
    out = subprocess.run([quartet, "dbc", "--profile", profile, "decode", "-"], input="\n".join(frames),
                         capture_output=True, timeout=300,
                         text=True, check=True).stdout.splitlines()
    check(len(out) == len(frames), f"decode printed {len(out)} lines for {len(frames)} frames")
    for line, (msg, data) in zip(out, expected):
        got = json.loads(line)
        ref = msg.decode(data, decode_choices=False, scaling=True)
        check(got["message"] == msg.name, f"{msg.name}: decoded as {got.get('message')}")
        want_crc = True if has_crc(msg) else None
        check(got.get("crc_valid") == want_crc, f"{msg.name} {data.hex()}: Rust says CRC {got.get('crc_valid')}")
        check(got["out_of_range"] == [], f"{msg.name}: out of range {got['out_of_range']}")
        for sig in msg.signals:
            check(close(got["signals"][sig.name], ref[sig.name], sig.scale),
                  f"{msg.name}.{sig.name}: Rust {got['signals'][sig.name]} cantools {ref[sig.name]}")
            if sig.choices and int(ref[sig.name]) in sig.choices:
                check(got["labels"].get(sig.name) == str(sig.choices[int(ref[sig.name])]),
                      f"{msg.name}.{sig.name}: label {got['labels'].get(sig.name)}")


def rust_to_cantools(db, quartet, profile, rng, n):
    requests, expected = [], []
    for msg in db.messages:
        for _ in range(n):
            values = {}
            for sig in msg.signals:
                if sig.name == "Crc":
                    continue
                lo, hi = raw_limits(sig)
                raw = rng.randint(lo, hi)
                # Off the grid by up to 0.45 step, but inside [min, max]: Rust must round to nearest.
                jitter = rng.uniform(-0.45, 0.45) if sig.scale != 1 else 0.0
                if (raw == lo and jitter < 0) or (raw == hi and jitter > 0):
                    jitter = -jitter
                values[sig.name] = (raw + jitter) * sig.scale + sig.offset
                values[sig.name] = round(values[sig.name], 12)
            requests.append(json.dumps({"message": msg.name, "signals": values}))
            expected.append((msg, values))
    out = subprocess.run([quartet, "dbc", "--profile", profile, "encode", "-"], input="\n".join(requests),
                         capture_output=True, timeout=300,
                         text=True, check=True).stdout.splitlines()
    check(len(out) == len(requests), f"encode printed {len(out)} lines for {len(requests)} requests")
    for line, (msg, values) in zip(out, expected):
        id_txt, hex_txt = line.split("#")
        data = bytes.fromhex(hex_txt)
        check(int(id_txt, 16) == msg.frame_id, f"{msg.name}: id {id_txt}")
        check(len(data) == msg.length, f"{msg.name}: {len(data)} bytes")
        if has_crc(msg):
            cb = crc_byte_of(msg)
            check(data[cb] == frame_crc(msg.frame_id, data, cb), f"{msg.name} {line}: CRC differs from the reference")
        raw = msg.decode(data, decode_choices=False, scaling=False)
        for sig in msg.signals:
            if sig.name == "Crc":
                continue
            want = round((values[sig.name] - sig.offset) / sig.scale)
            check(raw[sig.name] == want, f"{msg.name}.{sig.name} = {values[sig.name]}: raw {raw[sig.name]}, nearest {want}")
        check(seal(msg, {s.name: raw[s.name] * s.scale + s.offset for s in msg.signals if s.name != "Crc"}) == data,
              f"{msg.name}: cantools' encoding of the same values differs from {line}")


def frame_bits_worst_case(n):
    return 47 + 8 * n + (34 + 8 * n - 1) // 4


def busload(db, quartet, profile, limit):
    bitrate = db.dbc.attributes["Baudrate"].value
    total = sum(frame_bits_worst_case(m.length) * 1000.0 / m.cycle_time / bitrate * 100.0
                for m in db.messages if m.cycle_time)
    got = json.loads(subprocess.run([quartet, "dbc", "--profile", profile, "busload", "--json"],
                                    capture_output=True, text=True, check=True, timeout=60).stdout)
    check(abs(got["total_worst_case_pct"] - total) < 1e-9,
          f"bus load: quartet {got['total_worst_case_pct']} %, cantools {total} %")
    check(total <= limit, f"{profile}: worst-case bus load {total:.2f} % exceeds {limit} %")
    n_cyclic = sum(1 for m in db.messages if m.cycle_time)
    check(len(got["messages"]) == n_cyclic, "every cyclic message is in the table")
    print(f"bus load of {profile} (cantools): {total:.2f} % worst case at {bitrate / 1e6:g} Mbit/s")


def main():
    quartet = sys.argv[1]
    n = int(sys.argv[2]) if len(sys.argv) > 2 else 200
    for dbc, profile, limit in PROFILES:
        db = cantools.database.load_file(str(ROOT / "dbc" / dbc), strict=True)
        rng = random.Random(20261213)
        cantools_to_rust(db, quartet, profile, rng, n)
        rust_to_cantools(db, quartet, profile, rng, n)
        busload(db, quartet, profile, limit)
    print(f"cantools cross-check: {passed} passed, {failed} failed")
    sys.exit(1 if failed else 0)


if __name__ == "__main__":
    main()
