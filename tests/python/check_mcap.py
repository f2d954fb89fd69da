#!/usr/bin/env python3
"""Reads a quartet recording with the Python mcap package (not our code) and checks what a
post-analysis user relies on: the metadata, the topics and their encodings (the per-cycle
ones protobuf, decoded by the schema the file carries; /events and /session/summary JSON),
one record per cycle on each per-cycle topic, every transmitted frame valid against dbc/quartet.dbc (cantools)
with a correct CRC (independent reference), the lifecycle in /events, and that a linear
(non-seeking) reader sees the same messages.

Usage: check_mcap.py RECORDING.mcap
Prints 'mcap check: N passed, M failed'."""
import sys
from collections import Counter
from pathlib import Path

import cantools
from mcap.reader import NonSeekingReader

import recording

from tally import Tally
from e2e_ref import crc_byte_of, frame_crc

DBC = Path(__file__).resolve().parents[2] / "dbc" / "quartet.dbc"
TOPICS = {"/can/rx", "/can/tx", "/drive/feedback", "/control/state", "/loop/timing", "/events",
          "/session/summary"}
JSON_TOPICS = {"/events", "/session/summary"}
SCHEMAS = {"/can/rx": "quartet.CanFrames", "/can/tx": "quartet.CanFrames",
           "/drive/feedback": "quartet.DriveFeedback", "/control/state": "quartet.ControlState",
           "/loop/timing": "quartet.LoopTiming", "/events": "foxglove.Log",
           "/session/summary": "quartet.SessionSummary"}


def main():
    path = sys.argv[1]
    db = cantools.database.load_file(str(DBC), strict=True)
    check = Tally()

    with open(path, "rb") as f:
        reader = recording.reader(f)
        meta = {m.name: m.metadata for m in reader.iter_metadata()}
        check("quartet" in meta, "metadata record 'quartet'")
        for key in ("version", "config", "robot", "dbc", "controller"):
            check(bool(meta.get("quartet", {}).get(key)), f"metadata has {key}")
        counts, mcap_messages = Counter(), 0
        states, events, bad_tx, summary = [], [], 0, {}
        last = None
        for schema, channel, message, data in recording.messages(reader):
            counts[channel.topic] += 1
            if message is not last:
                mcap_messages, last = mcap_messages + 1, message
                want = ("jsonschema", "json") if channel.topic in JSON_TOPICS else ("protobuf", "protobuf")
                check((schema.encoding, channel.message_encoding) == want
                      and schema.name == SCHEMAS.get(channel.topic), f"{channel.topic}: {schema.name} {want}")
            if channel.topic == "/can/tx":
                fid, payload = data["id"], bytes.fromhex(data["data"])
                msg = db.get_message_by_frame_id(fid)
                msg.decode(payload)
                cb = crc_byte_of(msg)
                if payload[cb] != frame_crc(fid, payload, cb):
                    bad_tx += 1
            elif channel.topic == "/control/state":
                states.append(data["state"])
                for k in ("reference", "estimate", "error", "error_mm", "u_nm", "i_cmd_a", "h", "sum_nm",
                          "unproductive_nm", "gpc_cost"):
                    if k not in data:
                        check(False, f"/control/state lacks {k}")
                        break
            elif channel.topic == "/session/summary":
                summary = data
            elif channel.topic == "/events":
                events.append(data["message"])
                check(schema.name == "foxglove.Log" and "timestamp" in data and "level" in data, "events are foxglove.Log")
    check(set(counts) == TOPICS, f"topics {sorted(counts)}")
    check(counts["/session/summary"] == 1 and summary.get("state") == "stopped"
          and summary.get("cycles") == counts["/control/state"], f"one session summary: {summary}")
    n = counts["/control/state"]
    check(n > 100 and counts["/loop/timing"] == n and counts["/drive/feedback"] == n, f"one record per cycle: {dict(counts)}")
    check(counts["/can/tx"] >= n, "a command frame per cycle")
    check(bad_tx == 0, f"{bad_tx} transmitted frames with a wrong CRC")
    check(states and states[-1] == "stopped" and "running" in states, f"states end in stopped: {states[-1:]}")
    lifecycle = [e.split(":")[0] for e in events]
    check(lifecycle == ["init -> enabling", "enabling -> running", "running -> stopping", "stopping -> stopped"], f"lifecycle {lifecycle}")
    with open(path, "rb") as f:
        linear = sum(1 for _ in NonSeekingReader(f).iter_messages())
    check(linear == mcap_messages, f"linear reader saw {linear} of {mcap_messages} messages")
    print(f"mcap: {counts['/can/rx'] + counts['/can/tx']} frames in the batches of /can/rx and /can/tx")
    check.finish(f"mcap check: {mcap_messages} messages")


if __name__ == "__main__":
    main()
