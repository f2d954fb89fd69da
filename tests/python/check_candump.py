#!/usr/bin/env python3
"""Checks a `candump -L` capture against what a test sent: every captured frame decodes with
cantools against dbc/quartet.dbc to the values that were sent, and its CRC checks out in the
independent Python reference.

Usage: check_candump.py CANDUMP_LOG SENT_JSONL
Prints 'N passed, M failed' and exits non-zero on any failure.
"""
import json
import sys
from pathlib import Path

import cantools

from tally import Tally
import candump_log
from e2e_ref import crc_byte_of, frame_crc

DBC = Path(__file__).resolve().parents[2] / "dbc" / "quartet.dbc"


def main():
    db = cantools.database.load_file(str(DBC), strict=True)
    captured = [(fid, data) for _, fid, data in candump_log.frames(sys.argv[1])]
    sent = [json.loads(l) for l in Path(sys.argv[2]).read_text().splitlines() if l.strip()]
    check = Tally()

    check(len(captured) == len(sent), f"candump captured {len(captured)} frames, the test sent {len(sent)}")
    for (frame_id, data), want in zip(captured, sent):
        msg = db.get_message_by_frame_id(frame_id)
        check(msg.name == want["message"], f"{frame_id:03X}: {msg.name} but {want['message']} was sent")
        cb = crc_byte_of(msg)
        check(data[cb] == frame_crc(frame_id, data, cb), f"{frame_id:03X}#{data.hex()}: CRC")
        decoded = msg.decode(data, decode_choices=False, scaling=True)
        for sig in msg.signals:
            if sig.name in want["signals"]:
                check(abs(decoded[sig.name] - want["signals"][sig.name]) <= abs(sig.scale) * 1e-6,
                      f"{msg.name}.{sig.name}: cantools {decoded[sig.name]}, sent {want['signals'][sig.name]}")
    check.finish(f"candump/cantools check: {len(captured)} frames")


if __name__ == "__main__":
    main()
