#!/usr/bin/env python3
"""Reads a quartet recording with the Python mcap package (not our code) and checks what a
post-analysis user relies on: the metadata, the topics and their encodings (the per-cycle
ones protobuf, decoded by the schema the file carries; /events and /session/summary JSON),
one record per cycle (since 2026-12-18 one quartet.Cycle on /control/state, the frame topics
empty; read as its parts by recording.py), every transmitted frame valid against dbc/quartet.dbc (cantools)
with a correct CRC (independent reference), the lifecycle in /events, and that a linear
(non-seeking) reader sees the same messages.

Usage: check_mcap.py RECORDING.mcap
Prints 'mcap check: N passed, M failed'."""
import sys
import tomllib
from collections import Counter
from pathlib import Path

import cantools
from mcap.reader import NonSeekingReader

import recording

from tally import Tally
from e2e_ref import crc_byte_of, frame_crc

DBC = Path(__file__).resolve().parents[2] / "dbc" / "quartet.dbc"
# What a reader sees (a cycle's parts under the per-topic names), and the channels the
# file registers with their schemas.
TOPICS = {"/can/rx", "/can/tx", "/drive/feedback", "/control/state", "/loop/timing", "/events",
          "/session/summary"}
JSON_TOPICS = {"/events", "/session/summary"}
SCHEMAS = {"/can/rx": "quartet.CanFrames", "/can/tx": "quartet.CanFrames",
           "/control/state": "quartet.Cycle", "/events": "foxglove.Log",
           "/session/summary": "quartet.SessionSummary"}
CYCLE_FIELDS = ("k", "state", "t_run_us", "reference", "estimate", "velocity", "error_mm", "u_nm",
                "h", "sum_nm", "unproductive_norm_nm", "gpc_cost", "drives", "lateness_ns", "compute_ns",
                "rx", "tx")


_decoders = {}


def DECODE(schema):
    """The protobuf decoder of a schema (the mcap package's)."""
    if schema.id not in _decoders:
        from mcap_protobuf.decoder import DecoderFactory
        _decoders[schema.id] = DecoderFactory().decoder_for("protobuf", schema)
    return _decoders[schema.id]


def main():
    path = sys.argv[1]
    db = cantools.database.load_file(str(DBC), strict=True)
    check = Tally()

    with open(path, "rb") as f:
        reader = recording.reader(f)
        meta = {m.name: m.metadata for m in reader.iter_metadata()}
        check("quartet" in meta, "metadata record 'quartet'")
        for key in ("version", "config", "robot", "dbc", "controller", "monotonic_offset_ns", "torque_per_amp_nm_per_a"):
            check(bool(meta.get("quartet", {}).get(key)), f"metadata has {key}")
        # The loop's period: the effective configuration's [loop] period_us, in seconds.
        q = meta.get("quartet", {})
        period_us = tomllib.loads(q.get("effective_config", "")).get("loop", {}).get("period_us", 1000)
        check(float(q.get("loop_period_s", "nan")) == period_us * 1e-6,
              f"metadata loop_period_s {q.get('loop_period_s')} = [loop] period_us {period_us} µs")
        # Which run it is: a UUID v7 run id (its first 48 bits the start in ms), the host,
        # kernel and hashes of what it ran with, as python's own libraries compute them.
        import hashlib, os, uuid, datetime
        run_id = q.get("run_id", "")
        check(run_id and uuid.UUID(run_id).version == 7, f"metadata run_id {run_id!r} is a UUID v7")
        start = datetime.datetime.fromisoformat(q.get("start_utc", "1970-01-01T00:00:00Z").replace("Z", "+00:00"))
        check(run_id and abs(int(run_id.replace("-", "")[:12], 16) - start.timestamp() * 1000) < 1,
              f"run_id's time = start_utc {q.get('start_utc')}")
        check(q.get("host") == os.uname().nodename and q.get("kernel") == os.uname().release,
              f"host {q.get('host')!r}, kernel {q.get('kernel')!r}")
        check(q.get("robot_sha256") == hashlib.sha256(q.get("robot", "").encode()).hexdigest(), "robot_sha256")
        check(q.get("config_sha256") == hashlib.sha256(q.get("config", "").encode()).hexdigest(), "config_sha256")
        for key in ("rig", "commit", "trajectory_sha256", "profile"):
            check(bool(q.get(key)), f"metadata has {key}")
        # How the loop was timed, and which trajectory: a built-in one is named by its hash's name.
        check(q.get("mode") in ("lockstep", "wall-clock", "replay", "offline"), f"metadata mode {q.get('mode')!r}")
        check(q.get("trajectory_sha256", "").startswith("builtin:") == q.get("trajectory_name", "").startswith("builtin:")
              and (not q.get("trajectory_name", "").startswith("builtin:") or q["trajectory_name"] == q["trajectory_sha256"]),
              f"trajectory_name {q.get('trajectory_name')!r} agrees with trajectory_sha256 {q.get('trajectory_sha256')!r}")
        schemas = reader.get_summary().schemas
        registered = {c.topic: (schemas[c.schema_id], c.message_encoding)
                      for c in reader.get_summary().channels.values()}
        check(set(registered) == set(SCHEMAS), f"channels {sorted(registered)}")
        for topic, (schema, encoding) in registered.items():
            want = ("jsonschema", "json") if topic in JSON_TOPICS else ("protobuf", "protobuf")
            check((schema.encoding, encoding) == want and schema.name == SCHEMAS.get(topic),
                  f"{topic}: {schema.name} {want}")
        counts, mcap_messages = Counter(), 0
        states, events, bad_tx, summary = [], [], 0, {}
        last = None
        for schema, channel, message, data in recording.messages(reader):
            counts[channel.topic] += 1
            if message is not last:
                mcap_messages, last = mcap_messages + 1, message
                if schema.name == "quartet.Cycle":
                    raw = recording.plain(DECODE(schema)(message.data))
                    missing = [k for k in CYCLE_FIELDS if k not in raw]
                    check(not missing, f"/control/state lacks {missing}")
            if channel.topic == "/can/tx":
                fid, payload = data["id"], bytes.fromhex(data["data"])
                msg = db.get_message_by_frame_id(fid)
                msg.decode(payload)
                cb = crc_byte_of(msg)
                if payload[cb] != frame_crc(fid, payload, cb):
                    bad_tx += 1
            elif channel.topic == "/control/state":
                states.append(data["state"])
            elif channel.topic == "/session/summary":
                summary = data
            elif channel.topic == "/events":
                events.append(data["message"])
                check(schema.name == "foxglove.Log" and "timestamp" in data and "level" in data, "events are foxglove.Log")
    check(set(counts) == TOPICS, f"topics {sorted(counts)}")
    check(counts["/session/summary"] == 1 and summary.get("state") == "stopped"
          and summary.get("cycles") == counts["/control/state"], f"one session summary: {summary}")
    check(summary.get("identity", {}).get("run_id") == run_id, "the summary's identity is the metadata's")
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
    print(f"mcap: {counts['/can/rx'] + counts['/can/tx']} frames in the cycles' messages")
    check.finish(f"mcap check: {mcap_messages} messages")


if __name__ == "__main__":
    main()
