#!/usr/bin/env python3
"""Four CiA 402 drives built from python `canopen` (not from our Rust code): one
`canopen.LocalNode` per drive from plantsim/cia402.eds answers the master on IFACE (SDO
server, NMT slave, heartbeat producer, EMCY producer, RPDO/TPDO as canopen maps them), and
a small harness written from CiA 402 adds what a LocalNode leaves to the application: the
device state machine on the controlword (0x6040 → 0x6041), cyclic synchronous torque only
(0x6060 = 10, others aborted), the TPDOs on SYNC, and NMT reset → boot-up → pre-operational.

The power stages and the mechanism are quartet-plantsim's native drives on SIM_IFACE, in
lockstep: on every SYNC the harness turns each drive's target torque (‰ of the rated torque
0x6076, limited by 0x6072) into a motor current (I = T / kt, kt from the robot description)
in one native CurrentCommand (CRC and alive counter from the DBC comments), waits for the
four feedback frames, unwraps their 20-bit counts into the 32-bit position actual value
0x6064 and answers with the TPDOs. Entering/leaving Operation enabled enables/disables the
native drive; a fault reset clears its fault; a native fault puts the node in Fault with an
EMCY.

Drives that misbehave as field drives do, for the master's start-up checks:
  --mode-display NODE=MODE  accepts 0x6060 = 10 but shows MODE in 0x6061
  --deaf NODE               ignores every controlword (stays in Switch on disabled)
  --sto NODE=CODE           a safe torque off input low: in Fault from boot-up with error
                            code 0x603F = CODE (and its EMCY), which a fault reset cannot
                            clear

Prints 'ready' once listening and, on SIGTERM, a JSON summary.

Usage: canopen_drives.py IFACE SIM_IFACE [--node-ids 1,2,3,4] [misbehaviour ...]"""
import argparse
import json
import signal
import struct
import threading
import time
import tomllib
from pathlib import Path

import can
import cantools
import canopen
from canopen.sdo import SdoAbortedError

from e2e_ref import crc_byte_of, frame_crc

ROOT = Path(__file__).resolve().parents[2]
EDS = ROOT / "plantsim" / "cia402.eds"
DBC = ROOT / "dbc" / "quartet.dbc"
ROBOT = ROOT / "model" / "robots" / "default.toml"

# CiA 402 states and their statusword bits (bits 0-3, 5, 6; bit 9 remote).
NOT_READY, DISABLED, READY, SWITCHED_ON, ENABLED, QUICK_STOP, FAULT = (
    "not ready to switch on", "switch on disabled", "ready to switch on", "switched on",
    "operation enabled", "quick stop active", "fault")
STATUSWORD = {NOT_READY: 0x0000, DISABLED: 0x0040, READY: 0x0021, SWITCHED_ON: 0x0033,
              ENABLED: 0x0037, QUICK_STOP: 0x0017, FAULT: 0x0008}
REMOTE = 0x0200


def command(cw, previous):
    """The device control command of a controlword (CiA 402 table 'device control
    commands'); fault reset on the rising edge of bit 7."""
    if cw & 0x80:
        return "fault reset" if not previous & 0x80 else None
    if not cw & 0x02:
        return "disable voltage"
    if not cw & 0x04:
        return "quick stop"
    if not cw & 0x01:
        return "shutdown"
    return "enable operation" if cw & 0x08 else "switch on"


# The state machine's transitions (CiA 402 figure 'state machine'), by number.
TRANSITIONS = {
    (DISABLED, "shutdown"): READY,  # 2
    (READY, "switch on"): SWITCHED_ON,  # 3
    (READY, "enable operation"): ENABLED,  # 3 + 4
    (SWITCHED_ON, "enable operation"): ENABLED,  # 4
    (ENABLED, "switch on"): SWITCHED_ON,  # 5
    (SWITCHED_ON, "shutdown"): READY,  # 6
    (READY, "disable voltage"): DISABLED,  # 7
    (READY, "quick stop"): DISABLED,  # 7
    (ENABLED, "shutdown"): READY,  # 8
    (ENABLED, "disable voltage"): DISABLED,  # 9
    (SWITCHED_ON, "disable voltage"): DISABLED,  # 10
    (SWITCHED_ON, "quick stop"): DISABLED,  # 10
    (ENABLED, "quick stop"): QUICK_STOP,  # 11 (a torque drive stops at once: 12 follows)
    (QUICK_STOP, "disable voltage"): DISABLED,  # 12
    (QUICK_STOP, "enable operation"): ENABLED,  # 16
    (FAULT, "fault reset"): DISABLED,  # 15
}


class Sim:
    """quartet-plantsim's native drives in lockstep: the harness is their controller."""

    def __init__(self, iface):
        self.db = cantools.database.load_file(str(DBC), strict=True)
        self.bus = can.interface.Bus(channel=iface, interface="socketcan")
        self.cmd = self.db.get_message_by_name("CurrentCommand")
        self.ctl = self.db.get_message_by_name("DriveControl")
        self.counters = {"cmd": 0, "ctl": 0}
        self.faults = {}  # node -> native fault code name

    def _send(self, msg, key, signals):
        signals["AliveCounter"] = self.counters[key] = (self.counters[key] + 1) % 16
        signals["Crc"] = 0
        data = bytearray(msg.encode(signals, strict=True))
        cb = crc_byte_of(msg)
        data[cb] = frame_crc(msg.frame_id, bytes(data), cb)
        self.bus.send(can.Message(arbitration_id=msg.frame_id, data=data, is_extended_id=False))

    def control(self, node, request):
        self._send(self.ctl, "ctl", {"TargetNode": node, "Request": request})

    def step(self, amps, apply):
        """One period: the currents, then the four feedback frames {node: (counts, fault)}."""
        sig = {}
        for n in range(1, 5):
            sig[f"CurrentSetpoint{n}"] = amps[n - 1] if apply[n - 1] else 0.0
            sig[f"CurrentEnable{n}"] = int(apply[n - 1])
        self._send(self.cmd, "cmd", sig)
        fb = {}
        deadline = time.monotonic() + 5.0
        while len(fb) < 4 and time.monotonic() < deadline:
            m = self.bus.recv(0.5)
            if m is None:
                continue
            fid = m.arbitration_id
            if 0x181 <= fid <= 0x184:
                s = self.db.decode_message(fid, m.data, decode_choices=False)
                fb[fid - 0x180] = (s["EncoderCounts"], bool(s["StatusFault"] or s["StatusWatchdog"]))
            elif 0x81 <= fid <= 0x84:
                s = self.db.decode_message(fid, m.data)
                self.faults[fid - 0x80] = str(s["FaultCode"])
        return fb


class Drive:
    """One CiA 402 drive: a canopen LocalNode and its device state machine."""

    def __init__(self, network, node_id, slot, sim, kt):
        self.node = canopen.LocalNode(node_id, str(EDS))
        network.add_node(self.node)
        self.id, self.slot, self.sim, self.kt = node_id, slot, sim, kt
        self.state, self.cw_prev, self.mode = DISABLED, 0, 0
        self.target, self.counts, self.raw = 0, None, None
        self.rpdo_subscribed = None
        self.mode_display, self.deaf, self.sto = None, False, None  # misbehaviours
        self.stats = {"sdo_writes": 0, "rpdos": 0, "tpdos": 0, "emcys": 0, "resets": 0}
        self.node.add_read_callback(self.on_read)
        self.node.add_write_callback(self.on_write)
        network.subscribe(0, self.on_nmt)

    def nmt_state(self):
        return self.node.nmt.state

    def boot(self):
        self.node.nmt.send_command(130)  # initialising: the boot-up message
        self.node.nmt.state = "PRE-OPERATIONAL"  # heartbeat from 0x1017 starts here
        if self.sto is not None:
            self.fault(self.sto)  # the input is low from power-up on

    def go(self, new):
        """A state change and what it does to the power stage."""
        old, self.state = self.state, new
        if new == ENABLED and old != ENABLED:
            self.sim.control(self.slot + 1, 1)  # Enable
        elif old == ENABLED and new != ENABLED:
            self.sim.control(self.slot + 1, 2)  # Disable
        if old == FAULT and new == DISABLED:
            self.sim.control(self.slot + 1, 3)  # ClearFault
            self.node.emcy.reset()
        if new == QUICK_STOP:
            self.go(DISABLED)  # transition 12 once stopped: a torque drive stops at once

    def fault(self, code):
        if self.state != FAULT:
            self.go(FAULT)
            self.error_code = code
            self.node.emcy.send(code, 0x01)
            self.stats["emcys"] += 1

    def on_read(self, index, subindex, od):
        if index == 0x6041:
            return STATUSWORD[self.state] | REMOTE
        if index == 0x6061:
            return self.mode if self.mode_display is None else self.mode_display
        if index == 0x603F:
            return getattr(self, "error_code", 0) if self.state == FAULT else 0
        if index == 0x6064:
            return self.position()
        if index == 0x6077:
            return 0
        return None

    def on_write(self, index, subindex, od, data):
        self.stats["sdo_writes"] += 1
        if index == 0x6060:
            (mode,) = struct.unpack("<b", data)
            if mode != 10:
                raise SdoAbortedError(0x06090030)  # value range: CST only
            self.mode = mode
        elif index == 0x6040:
            (cw,) = struct.unpack("<H", data)
            cmd, self.cw_prev = command(cw, self.cw_prev), cw
            if self.deaf or (self.sto is not None and cmd == "fault reset"):
                return  # written, without effect: the state machine does not move
            new = TRANSITIONS.get((self.state, cmd))
            if new is not None:
                self.go(new)

    def on_nmt(self, can_id, data, timestamp):
        cs, target = data[0], data[1]
        if target not in (0, self.id):
            return
        if cs in (129, 130):
            # Reset: communication parameters (and for 129 the application's) to their
            # defaults, the drive disabled, boot-up, pre-operational.
            self.stats["resets"] += 1
            if self.state == ENABLED:
                self.go(DISABLED)
            for index in list(self.node.data_store):
                if cs == 129 or 0x1000 <= index <= 0x1FFF:
                    del self.node.data_store[index]
            if cs == 129:
                self.mode = 0
            self.unsubscribe_rpdo()
            self.boot()
        elif cs == 1:
            self.start_pdos()
        elif cs in (2, 128) and self.state == ENABLED:
            self.go(DISABLED)  # the PDOs end: no torque is kept

    def unsubscribe_rpdo(self):
        if self.rpdo_subscribed is not None:
            cob, cb = self.rpdo_subscribed
            self.node.network.unsubscribe(cob, cb)
            self.rpdo_subscribed = None

    def start_pdos(self):
        """Operational: the PDOs as the master mapped them (canopen reads the mapping)."""
        self.unsubscribe_rpdo()
        self.node.rpdo[1].read()
        self.node.tpdo[1].read()
        rpdo = self.node.rpdo[1]
        if rpdo.enabled:
            self.rpdo_subscribed = (rpdo.cob_id, rpdo.on_message)
            if self.on_rpdo not in rpdo.callbacks:
                rpdo.add_callback(self.on_rpdo)

    def on_rpdo(self, pdo_map):
        for var in pdo_map.map:
            if var.index == 0x6071:
                self.target = var.raw
        self.stats["rpdos"] += 1

    def current(self):
        """The motor current the target torque asks for (A), and whether it applies."""
        apply = self.nmt_state() == "OPERATIONAL" and self.state == ENABLED and self.mode == 10
        limit = self.node.sdo[0x6072].raw
        permille = max(-limit, min(limit, self.target))
        rated_nm = self.node.sdo[0x6076].raw * 1e-3
        amps = permille * 1e-3 * rated_nm / self.kt
        return max(-10.0, min(10.0, amps)), apply

    def feedback(self, raw):
        if self.counts is None:
            # The first reading is taken as a signed 20-bit count (the mechanism's start
            # pose may sit below the encoder's zero).
            self.counts = raw - (1 << 20) if raw >= 1 << 19 else raw
        else:
            d = (raw - self.raw) % (1 << 20)
            self.counts += d - (1 << 20) if d >= 1 << 19 else d
        self.raw = raw

    def position(self):
        c = self.counts or 0
        return (c + (1 << 31)) % (1 << 32) - (1 << 31)

    def on_sync(self):
        tpdo = self.node.tpdo[1]
        if self.nmt_state() != "OPERATIONAL" or not tpdo.enabled or tpdo.trans_type != 1:
            return
        for var in tpdo.map:
            if var.index == 0x6041:
                var.raw = STATUSWORD[self.state] | REMOTE
            elif var.index == 0x6064:
                var.raw = self.position()
        tpdo.transmit()
        self.stats["tpdos"] += 1


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("iface")
    ap.add_argument("sim_iface")
    ap.add_argument("--node-ids", default="1,2,3,4")
    ap.add_argument("--mode-display", action="append", default=[], metavar="NODE=MODE")
    ap.add_argument("--deaf", action="append", default=[], type=int, metavar="NODE")
    ap.add_argument("--sto", action="append", default=[], metavar="NODE=CODE")
    a = ap.parse_args()
    ids = [int(x) for x in a.node_ids.split(",")]
    kt = tomllib.loads(ROBOT.read_text())["drives"]["torque_constant_nm_per_a"]
    sim = Sim(a.sim_iface)
    network = canopen.Network()
    network.connect(channel=a.iface, interface="socketcan")
    drives = [Drive(network, nid, slot, sim, kt) for slot, nid in enumerate(ids)]
    by_id = {d.id: d for d in drives}
    for spec in a.mode_display:
        node, mode = spec.split("=")
        by_id[int(node)].mode_display = int(mode, 0)
    for node in a.deaf:
        by_id[node].deaf = True
    for spec in a.sto:
        node, code = spec.split("=")
        by_id[int(node)].sto = int(code, 0)
    lock = threading.Lock()
    stats = {"syncs": 0, "sim_timeouts": 0}

    def on_sync(can_id, data, timestamp):
        with lock:
            stats["syncs"] += 1
            out = [d.current() for d in drives]
            fb = sim.step([o[0] for o in out], [o[1] for o in out])
            if len(fb) < 4:
                stats["sim_timeouts"] += 1
            for slot, d in enumerate(drives):
                if slot + 1 in fb:
                    raw, faulted = fb[slot + 1]
                    d.feedback(raw)
                    if faulted:
                        d.fault(0x8250 if sim.faults.get(slot + 1) == "CommandWatchdog" else 0x1000)
                d.on_sync()

    network.subscribe(0x080, on_sync)
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    for d in drives:
        d.boot()
    print("ready", flush=True)
    stop.wait()
    network.disconnect()
    summary = dict(stats, drives={d.id: dict(d.stats, state=d.state, nmt=d.nmt_state())
                                  for d in drives})
    print(json.dumps(summary), flush=True)


if __name__ == "__main__":
    main()
