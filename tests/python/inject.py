#!/usr/bin/env python3
"""A hostile node on the bus (python-can, written from the DBC, not from our code): while a
HIL run goes on it injects, per drive, copies of feedback frames with a corrupted CRC byte
and replays of the frame LAG frames before (LAG = 1), at least SPACING = 40 frames apart
so that no drive sees more than 3 per 100 cycles (the daemon's error-burst trigger is 5); and frames no DBC message
accepts: unknown IDs, wrong lengths, extended IDs, remote frames. It injects only into the
first WINDOW feedback frames of each drive, so that every injection reaches the daemon
before its run ends.

A replay is rejected only while the receiver is at most 11 frames past the original (its
4-bit alive counter accepts steps of 1..4 and cannot tell a copy 16 frames old from a fresh
frame), so the node injects only at the head of the bus: it reads everything the socket
holds before it decides, and it decides on the newest frame. An injection due while the
node lags waits until it has caught up, however slow the machine. The node receives its
own frames back in bus order and reports, over its replays, the most genuine frames of the
drive that reached the bus between the newest frame it decided on and its copy
("replay_lag_max"; the replay is rejected while LAG + that ≤ 11): the drill's
precondition, measured.

Prints 'ready' once listening and, when told to stop (SIGTERM) or at its deadline, one JSON
line with what it did inject and how many genuine frames of each drive it had read ("seen").

Usage: inject.py IFACE [--per-drive N] [--foreign N] [--window FRAMES] [--deadline-s S]"""
import argparse
import json
import signal
import sys
import time

import can

FEEDBACK = range(0x181, 0x185)
LAG = 1
SPACING = 40  # feedback frames of one drive between two injections
FOREIGN = {
    "unknown": can.Message(arbitration_id=0x555, data=bytes(8), is_extended_id=False),
    "dlc": can.Message(arbitration_id=0x182, data=bytes(3), is_extended_id=False),
    "extended": can.Message(arbitration_id=0x1ABCDE01, data=bytes(8), is_extended_id=True),
    "remote": can.Message(arbitration_id=0x183, is_remote_frame=True, dlc=6, is_extended_id=False),
}


class Drive:
    """What the node knows of one drive's feedback stream."""

    def __init__(self, d):
        self.d = d
        self.seen = 0  # genuine feedback frames
        self.history = []  # the last LAG + 1 genuine payloads, newest last
        self.ours = {}  # payload of an injected frame -> genuine frames seen when sent
        self.injected = {"crc": 0, "replay": 0}
        self.next_at = SPACING - 10 * d  # staggered: the drives' injections do not coincide

    def genuine(self, data):
        self.seen += 1
        self.history = (self.history + [data])[-(LAG + 1):]

    def due(self, per_drive):
        """The next injection is due: at least SPACING frames after the last one."""
        done = self.injected["crc"] + self.injected["replay"]
        return done < per_drive and self.seen >= self.next_at and len(self.history) > LAG


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("iface")
    ap.add_argument("--per-drive", type=int, default=6, help="CRC + replay injections per drive")
    ap.add_argument("--foreign", type=int, default=5, help="frames of each foreign kind")
    ap.add_argument("--window", type=int, default=900, help="inject among a drive's first FRAMES feedback frames")
    ap.add_argument("--deadline-s", type=float, default=600.0, help="report and exit after S seconds at the latest")
    a = ap.parse_args()
    # Only the drives' feedback reaches this socket (kernel filters), and its own frames
    # come back to it in bus order.
    bus = can.interface.Bus(
        channel=a.iface,
        interface="socketcan",
        receive_own_messages=True,
        can_filters=[{"can_id": i, "can_mask": 0x7FF, "extended": False} for i in FEEDBACK],
    )
    done = {"stop": False}
    signal.signal(signal.SIGTERM, lambda *_: done.update(stop=True))
    drives = [Drive(d) for d in range(4)]
    foreign_left = {k: a.foreign for k in FOREIGN}
    replay_lag_max = 0
    deadline = time.monotonic() + a.deadline_s
    print("ready", flush=True)

    def send(msg):
        try:
            bus.send(msg)
            return True
        except can.CanError:
            return False

    def take(m):
        """One frame off the socket: a genuine frame, or one of ours coming back."""
        nonlocal replay_lag_max
        if m.is_remote_frame or m.is_extended_id or m.dlc != 6:
            return
        dr = drives[m.arbitration_id - 0x181]
        data = bytes(m.data)
        if data in dr.ours:
            replay_lag_max = max(replay_lag_max, dr.seen - dr.ours.pop(data))
        else:
            dr.genuine(data)

    while not done["stop"] and time.monotonic() < deadline:
        m = bus.recv(0.2)
        if m is None:
            continue
        take(m)
        # At the head of the bus: nothing more is queued for this socket.
        while (m := bus.recv(0)) is not None:
            take(m)
        for dr in drives:
            if dr.seen > a.window or not dr.due(a.per_drive):
                continue
            i = dr.injected["crc"] + dr.injected["replay"]
            fid = 0x181 + dr.d
            if i % 2 == 0:
                data = bytearray(dr.history[-1])
                data[5] ^= 0x5A  # the CRC byte of DriveFeedback
                kind = "crc"
            else:
                data = dr.history[-1 - LAG]
                kind = "replay"
            dr.ours[bytes(data)] = dr.seen
            if send(can.Message(arbitration_id=fid, data=data, is_extended_id=False)):
                dr.injected[kind] += 1
                dr.next_at = dr.seen + SPACING
            else:
                del dr.ours[bytes(data)]
        # Foreign frames: one per 7 feedback frames of drive 1.
        sent = sum(a.foreign - n for n in foreign_left.values())
        if drives[0].seen >= 7 * (sent + 1):
            for k, msg in FOREIGN.items():
                if foreign_left[k] > 0:
                    if send(msg):
                        foreign_left[k] -= 1
                    break
    report = {
        "crc": [dr.injected["crc"] for dr in drives],
        "replay": [dr.injected["replay"] for dr in drives],
        "foreign": sum(a.foreign - n for n in foreign_left.values()),
        "replay_lag_max": replay_lag_max,
        "seen": [dr.seen for dr in drives],
    }
    print(json.dumps(report), flush=True)
    bus.shutdown()


if __name__ == "__main__":
    sys.exit(main())
