#!/usr/bin/env python3
"""A hostile node on the bus (python-can, written from the DBC, not from our code): while a
HIL run goes on it injects, per drive, copies of feedback frames with a corrupted CRC byte
and replays of the frame from LAG frames before (LAG = 5; a 4-bit alive counter cannot tell
a copy that arrives 15 frames late from a fresh frame, so the node injects only while it
keeps up with the bus), spaced so that no drive sees more than 3 per 100 cycles
(the daemon's error-burst trigger is 5); and frames no DBC message accepts: unknown IDs,
wrong lengths, extended IDs, remote frames. It injects only into the first WINDOW feedback
frames of each drive, so that every injection reaches the daemon before its run ends.
Prints 'ready' once listening and, when told to stop (SIGTERM) or at its deadline, one JSON
line with what it did inject: a slow run injects fewer frames, and the test checks every
one of those.

Usage: inject.py IFACE [--per-drive N] [--foreign N] [--window FRAMES] [--deadline-s S]"""
import argparse
import json
import signal
import sys
import time
from collections import defaultdict, deque

import can

FEEDBACK = range(0x181, 0x185)
LAG = 5
SPACING = 40  # feedback frames of one drive between two injections


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("iface")
    ap.add_argument("--per-drive", type=int, default=6, help="CRC + replay injections per drive")
    ap.add_argument("--foreign", type=int, default=5, help="frames of each foreign kind")
    ap.add_argument("--window", type=int, default=1500, help="inject among a drive's first FRAMES feedback frames")
    ap.add_argument("--deadline-s", type=float, default=600.0, help="report and exit after S seconds at the latest")
    a = ap.parse_args()
    bus = can.interface.Bus(channel=a.iface, interface="socketcan", receive_own_messages=False)
    done = {"stop": False}
    signal.signal(signal.SIGTERM, lambda *_: done.update(stop=True))
    history = defaultdict(lambda: deque(maxlen=LAG + 1))
    seen = defaultdict(int)
    injected = {"crc": [0, 0, 0, 0], "replay": [0, 0, 0, 0], "foreign": 0}
    kinds = ["unknown", "dlc", "extended", "remote"]
    foreign_left = {k: a.foreign for k in kinds}
    deadline = time.monotonic() + a.deadline_s
    print("ready", flush=True)

    def send(msg):
        try:
            bus.send(msg)
            return True
        except can.CanError:
            return False

    while not done["stop"] and time.monotonic() < deadline:
        m = bus.recv(0.2)
        if m is None or m.is_extended_id or m.arbitration_id not in FEEDBACK or m.is_remote_frame:
            continue
        fid = m.arbitration_id
        d = fid - 0x181
        behind = time.time() - m.timestamp > 0.02  # this reader lags the bus: skip
        seen[fid] += 1
        history[fid].append(bytes(m.data))
        n = seen[fid]
        if n > a.window:
            continue
        # Stagger the drives so that their injections do not coincide.
        if n > 2 * LAG and (n + 10 * d) % SPACING == 0 and not behind:
            i = (n + 10 * d) // SPACING
            total = injected["crc"][d] + injected["replay"][d]
            if total < a.per_drive:
                if i % 2 == 0:
                    data = bytearray(m.data)
                    data[5] ^= 0x5A  # the CRC byte of DriveFeedback
                    if send(can.Message(arbitration_id=fid, data=data, is_extended_id=False)):
                        injected["crc"][d] += 1
                elif len(history[fid]) > LAG:
                    old = history[fid][-1 - LAG]
                    if send(can.Message(arbitration_id=fid, data=old, is_extended_id=False)):
                        injected["replay"][d] += 1
        # Foreign frames ride on drive 1's feedback, every 7th.
        if d == 0 and n % 7 == 0:
            for k in kinds:
                if foreign_left[k] > 0:
                    msg = {
                        "unknown": can.Message(arbitration_id=0x555, data=bytes(8), is_extended_id=False),
                        "dlc": can.Message(arbitration_id=0x182, data=bytes(3), is_extended_id=False),
                        "extended": can.Message(arbitration_id=0x1ABCDE01, data=bytes(8), is_extended_id=True),
                        "remote": can.Message(arbitration_id=0x183, is_remote_frame=True, dlc=6, is_extended_id=False),
                    }[k]
                    if send(msg):
                        foreign_left[k] -= 1
                        injected["foreign"] += 1
                    break
    print(json.dumps(injected), flush=True)
    bus.shutdown()


if __name__ == "__main__":
    sys.exit(main())
