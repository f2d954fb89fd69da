#!/usr/bin/env python3
"""The python `canopen` package (an implementation nobody here wrote) as the master of the
emulated CiA 402 drives (`quartet-plantsim --profile cia402 --mode lockstep`): it resets
node 1 and waits for its boot-up, reads every object of plantsim/cia402.eds over SDO (each
value's size per its data type, constants equal to the EDS defaults), remaps TPDO1 with
canopen's own procedure (statusword, torque actual, position actual), sets a heartbeat,
walks the CiA 402 state machine to Operation enabled, then commands a target torque
through RPDO1 and sends SYNC: every SYNC answers with the TPDO, the torque actual follows
the target, and the heartbeats come at their period of the drives' (lockstep) time. Then
quick stop active and back. Before that, canopen's pdo.read(); pdo.save() on every node,
and a restricted COB-ID refused. (The per-node RPDO deadline is tested in process:
plantsim/src/cia402/tests.rs; here the lockstep plant's time stands still without SYNC.)

Usage: canopen_master.py IFACE EDS
Prints 'canopen master check: N objects read, S SYNCs; P passed, F failed'."""
import sys
import time

import canopen
from canopen.objectdictionary import ODArray, ODRecord, ODVariable

from tally import Tally

SIZES = {0x02: 1, 0x03: 2, 0x04: 4, 0x05: 1, 0x06: 2, 0x07: 4}


def main():
    iface, eds = sys.argv[1], sys.argv[2]
    check = Tally()
    net = canopen.Network()
    net.connect(interface="socketcan", channel=iface)
    try:
        node = canopen.RemoteNode(1, eds)
        node.sdo.RESPONSE_TIMEOUT = 5.0  # the VM's emulated CPU is slow
        net.add_node(node)
        seen = []  # heartbeat/boot-up states, from before the reset on (no race)
        node.nmt.add_heartbeat_callback(seen.append)
        node.nmt.send_command(0x82)  # reset communication
        t0 = time.time()
        while 0 not in seen and time.time() - t0 < 10:
            time.sleep(0.01)
        check(0 in seen, "boot-up message after NMT reset communication")
        check(node.nmt.state == "PRE-OPERATIONAL", f"after boot-up: {node.nmt.state}")
        # Every object of the EDS, read over SDO.
        n = 0
        for obj in node.object_dictionary.values():
            if obj.index < 0x1000:
                continue  # [DummyUsage]'s data-type entries: mappable dummies, not objects to read
            entries = [obj] if isinstance(obj, ODVariable) else list(obj.values())
            for var in entries:
                data = node.sdo.upload(var.index, var.subindex)
                n += 1
                check(len(data) == SIZES[var.data_type],
                      f"{var.index:04X}:{var.subindex}: {len(data)} bytes for type {var.data_type:#x}")
                if var.access_type == "const" and var.default is not None:
                    got = var.decode_raw(data)
                    check(got == var.default, f"{var.index:04X}:{var.subindex} {var.name}: {got} vs EDS {var.default}")
        # Errors as CiA 301 says.
        try:
            node.sdo.download(0x6041, 0, b"\x00\x00")
            check(False, "writing the statusword was accepted")
        except canopen.SdoAbortedError as e:
            check(e.code == 0x06010002, f"write to read-only: abort {e.code:#010x}")
        try:
            node.sdo.upload(0x2000, 0)
            check(False, "a missing object was read")
        except canopen.SdoAbortedError as e:
            check(e.code == 0x06020000, f"missing object: abort {e.code:#010x}")
        try:
            node.sdo["Modes of operation"].raw = 9
            check(False, "mode 9 accepted")
        except canopen.SdoAbortedError as e:
            check(e.code == 0x06090030, f"mode 9: abort {e.code:#010x}")
        node.sdo["Modes of operation"].raw = 10
        # canopen's own read-then-save of every PDO round-trips on every node (issue 30, D2:
        # the RPDO's transmission type 255, its own default, was refused on write).
        for nid in (1, 2, 3, 4):
            other = node
            if nid != 1:
                other = canopen.RemoteNode(nid, eds)
                other.sdo.RESPONSE_TIMEOUT = 5.0
                net.add_node(other)
            why = ""
            try:
                other.pdo.read()
                other.pdo.save()
            except canopen.SdoAbortedError as e:
                why = f": abort {e.code:#010x}"
            check(why == "", f"node {nid}: pdo.read(); pdo.save(){why}")
            ttype = other.sdo[0x1400][2].raw
            check(ttype == 255, f"node {nid}: RPDO1 transmission type {ttype} after the save")
        # A COB-ID CiA 301 restricts (node 2's heartbeat, 0x702) is refused (D3).
        try:
            node.sdo[0x1800][1].raw = 0x80000000 | 0x702
            check(False, "a TPDO on 0x702 (node 2's heartbeat) was accepted")
        except canopen.SdoAbortedError as e:
            check(e.code == 0x06090030, f"restricted COB-ID: abort {e.code:#010x}")
        # TPDO1 remapped by canopen's own save procedure.
        node.tpdo.read()
        node.rpdo.read()
        tp = node.tpdo[1]
        tp.clear()
        tp.add_variable("Statusword")
        tp.add_variable("Torque actual value")
        tp.add_variable("Position actual value")
        tp.trans_type = 1
        tp.enabled = True
        node.tpdo.save()
        node.tpdo.subscribe()
        received = []
        tp.add_callback(lambda _map: received.append(1))
        mapped = [node.sdo[0x1A00][k].raw for k in (1, 2, 3)]
        check(mapped == [0x60410010, 0x60770010, 0x60640020], f"TPDO1 mapping read back: {[hex(m) for m in mapped]}")
        node.sdo["Producer heartbeat time"].raw = 100
        node.nmt.state = "OPERATIONAL"
        for cw in (0x06, 0x07, 0x0F):
            node.sdo["Controlword"].raw = cw
        sw = node.sdo["Statusword"].raw
        check(sw & 0x6F == 0x27, f"operation enabled: statusword {sw:#06x}")
        # Torque through RPDO1, SYNC by SYNC (the lockstep plant advances 1 ms per SYNC).
        node.rpdo[1]["Target torque"].raw = 500
        syncs, torque = 0, None
        for _ in range(300):
            before = len(received)
            node.rpdo[1].transmit()
            net.sync.transmit()
            syncs += 1
            t0 = time.time()
            while len(received) == before and time.time() - t0 < 5:
                time.sleep(0.0005)
            check(len(received) == before + 1, f"one TPDO after SYNC {syncs}: {len(received) - before}")
            torque = tp["Torque actual value"].raw
        sw = tp["Statusword"].raw
        check(sw & 0x6F == 0x27, f"TPDO statusword {sw:#06x}")
        check(torque is not None and abs(torque - 500) <= 30, f"torque actual {torque} ‰ for 500 ‰")
        # In lockstep the drives' time is the SYNCs': 300 ms of it, a heartbeat every 100 ms.
        beats = seen.count(5)
        check(2 <= beats <= 4, f"{beats} heartbeats 'operational' in 300 SYNCs at 100 ms")
        check(sw & 0x1000, f"statusword bit 12 in cyclic synchronous torque: {sw:#06x}")
        # Quick stop active, a state of its own, and its way back (D6).
        node.sdo["Controlword"].raw = 0x02
        sw = node.sdo["Statusword"].raw
        check(sw & 0x6F == 0x07, f"quick stop active: statusword {sw:#06x}")
        node.sdo["Controlword"].raw = 0x0F
        sw = node.sdo["Statusword"].raw
        check(sw & 0x6F == 0x27, f"operation enabled again after the quick stop: {sw:#06x}")
        node.sdo["Controlword"].raw = 0x00
        node.nmt.state = "PRE-OPERATIONAL"
        check.finish(f"canopen master check: {n} objects read, {syncs} SYNCs")
    finally:
        net.disconnect()


if __name__ == "__main__":
    try:
        main()
    except Exception as e:  # noqa: BLE001 — one line, never a traceback without a result
        import traceback
        traceback.print_exc()
        print(f"canopen master check: {type(e).__name__}: {e}; 0 passed, 1 failed")
        sys.exit(1)
