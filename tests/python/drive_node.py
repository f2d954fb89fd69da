#!/usr/bin/env python3
"""A third-party drive, written from dbc/quartet.dbc alone (cantools for every frame, the
CRC and counter rules from the DBC comments in e2e_ref.py): it speaks for drive N while
quartet-plantsim --external-drive N simulates that drive's motor and sends its sensor
readings (SimSensorN, 0x7F0 + N: 20-bit counts u32 LE, current i16 LE in 5 mA steps).

The drive: Boot -> Disabled at start (heartbeat); DriveControl to node 0 or N: Enable
(Disabled -> Enabled), Disable (Enabled -> Disabled), ClearFault (Fault -> Disabled); every
CurrentCommand with a good CRC and a fresh counter (1..4 steps ahead) is valid; the
feedback answering it goes out when the sensor reading of that command arrives; no valid
command for the watchdog time while Enabled -> Fault (CommandWatchdog), an emergency frame
and a heartbeat; a heartbeat every 100 ms and at every state change. Prints 'ready' once
listening and, on SIGTERM, a JSON summary.

Usage: drive_node.py IFACE --node N [--watchdog-ms MS]"""
import argparse
import json
import signal
import struct
import time
from pathlib import Path

import can
import cantools

from e2e_ref import crc_byte_of, frame_crc

DBC = Path(__file__).resolve().parents[2] / "dbc" / "quartet.dbc"


class Drive:
    def __init__(self, db, bus, node, watchdog_s):
        self.db, self.bus, self.node, self.watchdog_s = db, bus, node, watchdog_s
        self.fb = db.get_message_by_name(f"DriveFeedback{node}")
        self.hb = db.get_message_by_name(f"DriveHeartbeat{node}")
        self.em = db.get_message_by_name(f"DriveEmergency{node}")
        self.cmd = db.get_message_by_name("CurrentCommand")
        self.ctl = db.get_message_by_name("DriveControl")
        self.state, self.fault = "Boot", "NoFault"
        self.counters = {"fb": 0, "hb": 0, "em": 0}
        self.last_rx = {}  # id -> last accepted counter
        self.last_valid = None
        self.pending = False  # a valid command waits for its sensor reading
        self.t0 = time.monotonic()
        self.stats = {"commands": 0, "feedback": 0, "rejected_crc": 0, "rejected_counter": 0,
                      "heartbeats": 0, "faults": []}

    def send(self, msg, key, **signals):
        signals["AliveCounter"] = self.counters[key]
        self.counters[key] = (self.counters[key] + 1) % 16
        signals["Crc"] = 0
        data = bytearray(msg.encode(signals, strict=True))
        cb = crc_byte_of(msg)
        data[cb] = frame_crc(msg.frame_id, bytes(data), cb)
        self.bus.send(can.Message(arbitration_id=msg.frame_id, data=data, is_extended_id=False))

    def heartbeat(self):
        self.stats["heartbeats"] += 1
        self.send(self.hb, "hb", DriveState=self.state, FaultCode=self.fault, I2tLoad=0.0,
                  SupplyVoltage=24.0, RxCrcErrors=self.stats["rejected_crc"] % 256,
                  RxCounterErrors=self.stats["rejected_counter"] % 256)

    def set_state(self, state):
        if state != self.state:
            self.state = state
            self.heartbeat()

    def accept(self, msg, data):
        """CRC and alive counter of a frame to the drive (DBC comments)."""
        cb = crc_byte_of(msg)
        if frame_crc(msg.frame_id, data, cb) != data[cb]:
            self.stats["rejected_crc"] += 1
            return None
        sig = msg.decode(data, decode_choices=False)
        c, last = sig["AliveCounter"], self.last_rx.get(msg.frame_id)
        if last is not None and not 1 <= (c - last) % 16 <= 4:
            self.stats["rejected_counter"] += 1
            return None
        self.last_rx[msg.frame_id] = c
        return sig

    def on_frame(self, m):
        fid, data = m.arbitration_id, bytes(m.data)
        if m.is_extended_id or m.is_remote_frame:
            return
        if fid == self.ctl.frame_id and len(data) == self.ctl.length:
            sig = self.accept(self.ctl, data)
            if sig and sig["TargetNode"] in (0, self.node):
                req = str(self.ctl.get_signal_by_name("Request").choices[sig["Request"]])
                if req == "Enable" and self.state == "Disabled":
                    self.last_valid = time.monotonic()
                    self.set_state("Enabled")
                elif req == "Disable" and self.state == "Enabled":
                    self.set_state("Disabled")
                elif req == "ClearFault" and self.state == "Fault":
                    self.fault = "NoFault"
                    self.set_state("Disabled")
        elif fid == self.cmd.frame_id and len(data) == self.cmd.length:
            if self.accept(self.cmd, data) is not None:
                self.stats["commands"] += 1
                self.last_valid = time.monotonic()
            self.pending = True  # a SYNC is answered even when its content was rejected
        elif fid == 0x7F0 + self.node and self.pending:
            counts, code = struct.unpack("<Ih", data[:6])
            self.pending = False
            self.stats["feedback"] += 1
            self.send(self.fb, "fb", EncoderCounts=counts, MotorCurrent=code * 0.005,
                      StatusEnabled=int(self.state == "Enabled"),
                      StatusWatchdog=int(self.fault == "CommandWatchdog"),
                      StatusOvercurrent=0, StatusFault=int(self.state == "Fault"))

    def tick(self):
        now = time.monotonic()
        if self.state == "Enabled" and self.last_valid and now - self.last_valid > self.watchdog_s:
            self.state, self.fault = "Fault", "CommandWatchdog"
            self.stats["faults"].append("CommandWatchdog")
            self.send(self.em, "em", FaultCode="CommandWatchdog", DriveState="Fault", FaultCurrent=0.0,
                      UptimeMs=int((now - self.t0) * 1000) % (1 << 24))
            self.heartbeat()


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("iface")
    ap.add_argument("--node", type=int, required=True, choices=[1, 2, 3, 4])
    ap.add_argument("--watchdog-ms", type=float, default=20.0)
    a = ap.parse_args()
    db = cantools.database.load_file(str(DBC), strict=True)
    bus = can.interface.Bus(channel=a.iface, interface="socketcan", receive_own_messages=False)
    drive = Drive(db, bus, a.node, a.watchdog_ms * 1e-3)
    stop = {"now": False}
    signal.signal(signal.SIGTERM, lambda *_: stop.update(now=True))
    drive.set_state("Disabled")
    print("ready", flush=True)
    next_hb = time.monotonic() + 0.1
    while not stop["now"]:
        m = bus.recv(0.01)
        if m is not None:
            drive.on_frame(m)
        drive.tick()
        if time.monotonic() >= next_hb:
            drive.heartbeat()
            next_hb += 0.1
    print(json.dumps(dict(drive.stats, state=drive.state)), flush=True)
    bus.shutdown()


if __name__ == "__main__":
    main()
