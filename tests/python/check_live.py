#!/usr/bin/env python3
"""The live view checked with a client nobody here wrote (`websockets`, the Foxglove
WebSocket protocol spoken from its specification, offering only its subprotocol
foxglove.websocket.v1; the SDK's name foxglove.sdk.v1 accepted too, any other refused):
`quartet demo --lockstep --socket S --live 127.0.0.1:PORT --record F` advertises the recording's five topics with the recording's
schemas (/control/state and the frame topics protobuf, their FileDescriptorSet decoded by the
protobuf package; /events and /session/summary JSON); a subscription to /control/state gets
every 10th cycle (100 Hz of a 1 kHz loop) as `quartet.Cycle` with the cycle's frames, each
message the very bytes the recording holds for that cycle (read back with the mcap package);
operator requests (controller, projection) and a stop over the operator socket show on
/events, which is the recording's /events message for message, and the demo exits 0. A non-loopback
address without --live-allow-remote is refused.

Usage: check_live.py QUARTET_BINARY WORKDIR"""
import base64
import json
import os
import socket
import struct
import subprocess
import sys
import time

from google.protobuf import descriptor_pb2, descriptor_pool, message_factory
from mcap.reader import make_reader
from websockets.exceptions import ConnectionClosed
from websockets.sync.client import connect

import recording

TOPICS = {"/control/state": "quartet.Cycle", "/events": "foxglove.Log",
          "/session/summary": "quartet.SessionSummary",
          "/can/rx": "quartet.CanFrames", "/can/tx": "quartet.CanFrames"}
JSON_TOPICS = {"/events", "/session/summary"}


def message_class(channel):
    """The class of a protobuf channel's messages, from the FileDescriptorSet it advertises
    (base64, as the protocol sends binary schemas)."""
    fds = descriptor_pb2.FileDescriptorSet.FromString(base64.b64decode(channel["schema"]))
    pool = descriptor_pool.DescriptorPool()
    for f in fds.file:
        pool.Add(f)
    return message_factory.GetMessageClass(pool.FindMessageTypeByName(channel["schemaName"]))


def main():
    quartet, work = sys.argv[1], sys.argv[2]
    os.makedirs(work, exist_ok=True)
    sock = os.path.join(work, "live.sock")
    port = 20000 + os.getpid() % 20000
    passed, failed = 0, 0

    def check(ok, what):
        nonlocal passed, failed
        if ok:
            passed += 1
        else:
            failed += 1
            print(f"FAIL: {what}")

    # Refused: another address without --live-allow-remote.
    r = subprocess.run([quartet, "demo", "--lockstep", "--live", "0.0.0.0:1"],
                       capture_output=True, text=True, timeout=60)
    check(r.returncode == 2 and "needs --live-allow-remote" in r.stderr,
          f"remote refused: {r.returncode} {r.stderr!r}")

    err = open(os.path.join(work, "live-demo.err"), "w")
    rec = os.path.join(work, f"live-{os.getpid()}-{time.time_ns()}.mcap")
    demo = subprocess.Popen([quartet, "demo", "--lockstep", "--socket", sock,
                             "--live", f"127.0.0.1:{port}", "--record", rec], stderr=err)
    try:
        ws = None
        t0 = time.monotonic()
        while ws is None and time.monotonic() - t0 < 30:
            try:
                ws = connect(f"ws://127.0.0.1:{port}", subprotocols=["foxglove.websocket.v1"],
                             open_timeout=5)
            except OSError:
                time.sleep(0.1)
        check(ws is not None, "connected within 30 s")
        check(ws.subprotocol == "foxglove.websocket.v1", f"subprotocol {ws.subprotocol}")
        with connect(f"ws://127.0.0.1:{port}", subprotocols=["foxglove.sdk.v1"], open_timeout=5) as sdk:
            check(sdk.subprotocol == "foxglove.sdk.v1", f"the SDK's name: {sdk.subprotocol}")
        try:
            connect(f"ws://127.0.0.1:{port}", subprotocols=["rosbridge"], open_timeout=5).close()
            check(False, "another subprotocol refused")
        except Exception as e:  # the handshake's HTTP 400, with the names served
            body = getattr(getattr(e, "response", None), "body", b"") or b""
            check(b"foxglove.websocket.v1" in body, f"another subprotocol refused, naming the served: {e!r} {body!r}")
        channels = {}
        while set(channels) != set(TOPICS) and time.monotonic() - t0 < 60:
            m = json.loads(ws.recv(timeout=10))
            if m.get("op") == "advertise":
                for c in m["channels"]:
                    channels[c["topic"]] = c
        check(set(channels) == set(TOPICS), f"advertised {sorted(channels)}")
        for topic, schema in TOPICS.items():
            c = channels.get(topic, {})
            want = ("json", "jsonschema") if topic in JSON_TOPICS else ("protobuf", "protobuf")
            got = (c.get("encoding"), c.get("schemaEncoding"))
            check(c.get("schemaName") == schema and got == want, f"{topic}: {c.get('schemaName')} {got}")
            if topic in JSON_TOPICS:
                check("properties" in json.loads(c.get("schema", "{}")), f"{topic}: a JSON schema")
            else:
                check(message_class(c).DESCRIPTOR.full_name == schema, f"{topic}: its descriptor")
        state_class = message_class(channels["/control/state"])
        ws.send(json.dumps({"op": "subscribe", "subscriptions": [
            {"id": 1, "channelId": channels["/control/state"]["id"]},
            {"id": 2, "channelId": channels["/events"]["id"]}]}))
        ks, stamps, live = [], [], {}
        while len(ks) < 200:
            m = ws.recv(timeout=10)
            if isinstance(m, bytes) and m[0] == 1:
                sub, stamp = struct.unpack_from("<IQ", m, 1)
                if sub == 1:
                    v = recording.plain(state_class.FromString(m[13:]))
                    ks.append(v["k"])
                    stamps.append(stamp)
                    live[v["k"]] = (stamp, bytes(m[13:]), v)
                    if len(ks) == 1:
                        check({"reference", "estimate", "u_nm", "drives", "rx", "tx", "error_mm"}
                              <= set(v), f"the recording's fields: {sorted(v)}")
        steps = {b - a for a, b in zip(ks, ks[1:])}
        check(steps == {10}, f"every 10th cycle (100 Hz): steps {sorted(steps)[:5]}")
        check(all(b > a for a, b in zip(stamps, stamps[1:])), "timestamps increase")
        # Operator requests and a stop over the operator socket: on /events, then the demo
        # ends.
        for req in (b'{"cmd":"controller","name":"psd"}', b'{"cmd":"projection","on":true}',
                    b'{"cmd":"stop"}'):
            s = socket.socket(socket.AF_UNIX)
            s.connect(sock)
            s.sendall(req + b"\n")
            check(b'"ok":true' in s.recv(4096), f"{req} accepted")
            s.close()
        # The requests' notes come from the operator's thread, the state change from the
        # loop's; a note is sent before its request acts, so the stop's note arrives before
        # the state change it caused (read until both, within 10 s).
        wanted = ("operator: controller psd: accepted", "operator: projection on: accepted",
                  "operator: stop: accepted")
        seen, events, texts = None, [], []
        deadline = time.monotonic() + 10
        while (seen is None or not set(wanted) <= set(texts)) and time.monotonic() < deadline:
            try:
                m = ws.recv(timeout=max(0.01, deadline - time.monotonic()))
            except (TimeoutError, ConnectionClosed):
                break
            if isinstance(m, bytes) and m[0] == 1 and struct.unpack_from("<I", m, 1)[0] == 2:
                stamp = struct.unpack_from("<Q", m, 5)[0]
                events.append((stamp, bytes(m[13:])))
                e = json.loads(m[13:])
                texts.append(e["message"])
                if e.get("to") == "stopping":
                    seen = e["message"]
        check(seen == "running -> stopping: stop requested", f"/events: {seen}")
        for want in wanted:
            check(want in texts, f"live /events has {want!r}: {texts}")
        check("operator: stop: accepted" in texts and seen in texts
              and texts.index("operator: stop: accepted") < texts.index(seen),
              f"the stop's note before the change it caused: {texts}")
        events.sort(key=lambda e: e[0])
        check(demo.wait(timeout=60) == 0, "the demo exits 0")
        # Running cycles carry their frames: the four answers taken, the command sent.
        running = [v for _, _, v in live.values() if v["state"] == "running"]
        check(len(running) > 100 and all(
            {0x181, 0x182, 0x183, 0x184} <= {f["id"] for f in v["rx"]}
            and 0x100 in {f["id"] for f in v["tx"]} for v in running),
            f"{len(running)} running cycles, each with the four answers and its command")
        # The very bytes and log times of the file.
        with open(rec, "rb") as f:
            filed = {}
            for _, ch, msg in make_reader(f).iter_messages(topics=["/control/state"]):
                k = state_class.FromString(msg.data).k
                if k in live:
                    filed[k] = (msg.log_time, msg.data)
        same = sum(1 for k, (t, b, _) in live.items() if filed.get(k) == (t, b))
        check(same == len(live), f"{same} of {len(live)} live messages are the recording's bytes and times")
        # /events live from the subscription on: the recording's, message for message.
        with open(rec, "rb") as f:
            filed_events = [(msg.log_time, bytes(msg.data))
                            for _, _, msg in make_reader(f).iter_messages(topics=["/events"])]
        start = filed_events.index(events[0]) if events and events[0] in filed_events else -1
        def said(evs):
            return [(t, json.loads(b).get("message")) for t, b in evs]
        check(start >= 0 and filed_events[start:start + len(events)] == events,
              f"{len(events)} live /events messages are the recording's from the subscription on"
              f" (live: {said(events)}; recorded: {said(filed_events)})")
    finally:
        if demo.poll() is None:
            demo.kill()
    if not failed and os.path.exists(rec):
        os.remove(rec)  # this check's own scratch recording; kept where a check failed
    print(f"live check: {len(channels)} topics, {len(ks)} /control/state messages; "
          f"{passed} passed, {failed} failed")
    sys.exit(1 if failed else 0)


if __name__ == "__main__":
    main()
