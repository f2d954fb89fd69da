#!/usr/bin/env python3
"""Independent decoding of the CiA 402 HIL run: `candump -L` recorded its whole interface
while `quartet-plantsim --profile cia402` (the drives as CANopen nodes) and `quartet run`
(their master) talked over it. Every captured frame must decode with cantools against
dbc/cia402.dbc (start-up SDOs, NMT, boot-ups and heartbeats included); the start-up must
show NMT reset communication, four boot-ups, SDO writes of 0x6060 = 10 and NMT start; and
the run's MCAP file (Python mcap reader) must hold the cyclic frames the capture shows, in
order, with each TPDO's position actual equal to the counts the daemon recorded and each
RPDO's target torques equal to the daemon's commanded currents converted to per mille of
the rated torque it read (from the recording's metadata).

Usage: check_cia402_candump.py CAPTURE RUN.mcap
Prints 'cia402 candump check: N frames (S SDO, T TPDO, R RPDO, Y SYNC); P passed, F failed'."""
import re
import sys
from collections import defaultdict
from pathlib import Path

import cantools
import recording

import candump_log
from tally import Tally

DBC = Path(__file__).resolve().parents[2] / "dbc" / "cia402.dbc"


def main():
    capture, path = sys.argv[1], sys.argv[2]
    db = cantools.database.load_file(str(DBC), strict=True)
    by_id = {m.frame_id: m for m in db.messages}
    check = Tally()
    frames = candump_log.frames(capture)
    check(len(frames) > 5000, f"{capture}: {len(frames)} frames captured")
    kinds = defaultdict(int)
    for _, fid, data in frames:
        msg = by_id.get(fid)
        if msg is None:
            check(False, f"unknown id {fid:#x} ({data.hex()})")
            continue
        try:
            msg.decode(data, decode_choices=False)
            check(True, "")
        except Exception as e:  # noqa: BLE001
            check(False, f"{fid:#x} {data.hex()}: {e}")
        kind = ("SDO" if 0x581 <= fid <= 0x604 else "TPDO" if 0x181 <= fid <= 0x184 else
                "RPDO" if fid == 0x200 else "SYNC" if fid == 0x080 else "other")
        kinds[kind] += 1
    # The start-up as CiA 301/402 want it.
    texts = [f"{fid:03X}#{data.hex().upper()}" for _, fid, data in frames]
    check("000#8200" in texts, "NMT reset communication to all nodes")
    for n in range(1, 5):
        check(f"70{n}#00" in texts, f"boot-up of node {n}")
        check(f"60{n}#2F6060000A000000" in texts, f"node {n}: SDO write 0x6060 = 10 (CST)")
        check(f"58{n}#6060600000000000" in texts, f"node {n}: its confirmation")
    check("000#0100" in texts, "NMT start")
    # The recording against the capture.
    rec = defaultdict(list)
    fb, st, meta = {}, {}, {}
    with open(path, "rb") as f:
        reader = recording.reader(f)
        for m in reader.iter_metadata():
            meta.update(m.metadata)
        for _, ch, _, d in recording.messages(reader, per_amp=recording.torque_per_amp(reader), log_time_order=False):
            if ch.topic in ("/can/rx", "/can/tx"):
                rec[d["id"]].append((d["k"], bytes.fromhex(d["data"])))
            elif ch.topic == "/drive/feedback":
                fb[d["k"]] = d["drives"]
            elif ch.topic == "/control/state":
                st[d["k"]] = d
    per_id = defaultdict(list)
    for _, fid, data in frames:
        per_id[fid].append(data)
    for fid, seq in rec.items():
        cap = per_id.get(fid, [])
        payloads = [p for _, p in seq]
        starts = [i for i in range(len(cap)) if cap[i] == payloads[0]]
        check(any(cap[i:i + len(payloads)] == payloads for i in starts),
              f"the {len(payloads)} recorded frames of {fid:#x} are a contiguous run of the capture")
    check(len(rec.get(0x200, [])) > 1000, f"{len(rec.get(0x200, []))} RPDOs recorded")
    for n in range(1, 5):
        for k, data in rec.get(0x180 + n, []):
            d = fb.get(k, [None] * 4)[n - 1]
            if d is None:
                continue
            sig = by_id[0x180 + n].decode(data, decode_choices=False)
            raw = d.get("counts_raw", d["counts"] & 0xFFFFFFFF)  # protobuf: only the unwrapped counts
            check(sig["PositionActual"] & 0xFFFFFFFF == raw,
                  f"k={k} drive {n}: position {sig['PositionActual']} vs recorded {raw}")
    rated = [int(v) for v in re.findall(r"rated_torque_mnm = (\d+)", meta.get("drives", ""))]
    check(len(rated) == 4, f"the recording names the four rated torques: {meta.get('drives')}")
    kt = float(re.search(r"torque_constant_nm_per_a\s*=\s*([0-9.eE+-]+)", meta.get("robot", "")).group(1))
    for k, data in rec.get(0x200, []):
        s = st.get(k)
        if s is None or len(rated) != 4:
            continue
        sig = by_id[0x200].decode(data, decode_choices=False)
        for n in range(1, 5):
            want = max(-5000, min(5000, round(s["i_cmd_a"][n - 1] * kt * 1e6 / rated[n - 1])))
            check(abs(sig[f"TargetTorque{n}"] - want) <= 1,
                  f"k={k}: target torque {n} {sig[f'TargetTorque{n}']} ‰ vs {want} ‰ commanded")
    check.finish(f"cia402 candump check: {len(frames)} frames ({kinds['SDO']} SDO, {kinds['TPDO']} TPDO, "
                 f"{kinds['RPDO']} RPDO, {kinds['SYNC']} SYNC)")


if __name__ == "__main__":
    main()
