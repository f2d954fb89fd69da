#!/usr/bin/env python3
"""Recomputes the metrics of `quartet analyze` from the same recording with the Python mcap
package and the DBC (cantools), not our code, following the definitions in
analysis/src/metrics.rs, and compares every figure: integers exactly, reals within
1e-9 relative.

Usage: check_analysis.py RECORDING.mcap METRICS.json
Prints 'analysis check: N passed, M failed'."""
import json
import math
import sys
import tomllib
from collections import defaultdict
from pathlib import Path

import cantools
import recording

from e2e_ref import crc_byte_of, frame_crc

DBC = Path(__file__).resolve().parents[2] / "dbc" / "quartet.dbc"
BITRATE = 1_000_000


def crc15(bits):
    crc = 0
    for b in bits:
        nxt = b ^ ((crc >> 14) & 1)
        crc = (crc << 1) & 0x7FFF
        if nxt:
            crc ^= 0x4599
    return crc


def frame_bits(fid, extended, data):
    """Bit times of a classic CAN data frame: SOF..CRC with stuff bits, then CRC delimiter,
    ACK slot and delimiter, EOF and the interframe space (13)."""
    bits = []

    def push(v, n):
        bits.extend((v >> i) & 1 for i in reversed(range(n)))

    push(0, 1)
    if extended:
        push(fid >> 18, 11), push(1, 1), push(1, 1), push(fid & 0x3FFFF, 18), push(0, 1), push(0, 2)
    else:
        push(fid, 11), push(0, 1), push(0, 2)
    push(len(data), 4)
    for b in data:
        push(b, 8)
    push(crc15(bits), 15)
    stuffed, last, run = 0, bits[0], 0
    for b in bits:
        if b == last:
            run += 1
        else:
            last, run = b, 1
        if run == 5:
            stuffed += 1
            last, run = 1 - b, 1
    return len(bits) + stuffed + 13


def stats(v):
    n = max(len(v), 1)
    return {"mean": sum(v) / n, "rms": math.sqrt(sum(x * x for x in v) / n),
            "max_abs": max((abs(x) for x in v), default=0.0)}


def err_stats(v):
    s = stats(v)
    return {"rms": s["rms"], "max_abs": s["max_abs"], "final": v[-1] if v else 0.0}


def pct(v):
    v = sorted(x for x in v if x is not None and math.isfinite(x))
    n = len(v)
    if n == 0:
        return {"n": 0, "p50": 0.0, "p99": 0.0, "p999": 0.0, "max": 0.0, "mean": 0.0}
    q = lambda q: v[min(max(math.ceil(q * n), 1), n) - 1]
    return {"n": n, "p50": q(0.5), "p99": q(0.99), "p999": q(0.999), "max": v[-1], "mean": sum(v) / n}


def main():
    rec_path, metrics_path = sys.argv[1], sys.argv[2]
    got = json.loads(Path(metrics_path).read_text())
    db = cantools.database.load_file(str(DBC), strict=True)
    by_id = {m.frame_id: m for m in db.messages}
    state, fb, tm = {}, {}, {}
    ids = defaultdict(lambda: {"frames": 0, "bits": 0, "crc_errors": 0, "foreign": 0})
    with open(rec_path, "rb") as f:
        reader = recording.reader(f)
        meta = {m.name: m.metadata for m in reader.iter_metadata()}["quartet"]
        period = tomllib.loads(meta["effective_config"])["loop"]["period_us"] * 1e-6
        topics = ["/control/state", "/drive/feedback", "/loop/timing", "/can/rx", "/can/tx"]
        for _, channel, _, m in recording.messages(reader, per_amp=recording.torque_per_amp(reader), topics=topics):
            t = channel.topic
            if t == "/control/state":
                state[m["k"]] = m
            elif t == "/drive/feedback":
                fb[m["k"]] = m
            elif t == "/loop/timing":
                tm[m["k"]] = m
            else:
                data = bytes.fromhex(m["data"])
                d = ids[(t[-2:], m["id"])]
                d["frames"] += 1
                d["bits"] += frame_bits(m["id"], m["extended"], data)
                msg = None if m["extended"] else by_id.get(m["id"])
                if msg is None or msg.length != len(data):
                    d["foreign"] += 1
                elif frame_crc(m["id"], data, crc_byte_of(msg)) != data[crc_byte_of(msg)]:
                    d["crc_errors"] += 1
    ks = sorted(k for k in state if k in fb and k in tm)
    running = [state[k] for k in ks if state[k]["state"] == "running"]
    run_fb = [fb[k] for k in ks if state[k]["state"] == "running"]
    e = lambda a, s: [(c["reference"][a] - c["estimate"][a]) * s for c in running]
    ex, ey = e("x", 1e3), e("y", 1e3)
    want = {
        "run.cycles": len(ks),
        "run.running_cycles": len(running),
        "tracking.x_mm": err_stats(ex),
        "tracking.y_mm": err_stats(ey),
        "tracking.psi_mrad": err_stats(e("psi", 1e3)),
        "tracking.position_mm": err_stats([math.hypot(a, b) for a, b in zip(ex, ey)]),
        "motor_load_n2m2s": sum(sum(u * u for u in c["u_nm"]) * period for c in running),
        # protobuf's absent float is 0.0 (JSON recordings: none); the recorded float widened.
        "tracking.path_lag_max_s": max([0.0] + [c.get("path_lag_s", 0.0) for c in running]),
        "tracking.path_lag_final_s": running[-1].get("path_lag_s", 0.0) if running else 0.0,
    }
    un = stats([c["unproductive_norm_nm"] for c in running])
    want["unproductive"] = {"mean_nm": un["mean"], "rms_nm": un["rms"], "max_nm": un["max_abs"],
                            "final_nm": running[-1]["unproductive_norm_nm"] if running else 0.0}
    # The hold: running cycles whose reference equals the cycle's before (of any state).
    still, prev = set(), None
    for k in ks:
        ref = state[k]["reference"]
        if state[k]["state"] == "running" and ref == prev:
            still.add(k)
        prev = ref
    # I²t by the robot's ratings (theta' = (i^2/I_cont^2 - theta)/tau, exact per constant step).
    drives_cfg = tomllib.loads(meta["robot"]).get("drives", {})
    i_cont = drives_cfg.get("continuous_current_a", 2.0)
    tau = drives_cfg.get("thermal_time_constant_s", 10.0)
    decay = math.exp(-period / tau)
    for i in range(4):
        load, peak = 0.0, 0.0
        for k in ks:
            target = (fb[k]["drives"][i]["current_a"] / i_cont) ** 2
            load = target + (load - target) * decay
            peak = max(peak, load)
        want[f"drives.{i}.i2t_peak"] = peak
        want[f"drives.{i}.hold_current_meas_a"] = stats(
            [fb[k]["drives"][i]["current_a"] for k in ks if k in still])
        want[f"drives.{i}.current_offset_a"] = stats(
            [fb[k]["drives"][i]["current_a"] - c["i_cmd_a"][i]
             for k, c in ((k, state[k]) for k in ks) if c["state"] == "running"])["mean"]
    for i in range(4):
        want[f"drives.{i}"] = {
            "node": i + 1,
            "current_cmd_a": stats([c["i_cmd_a"][i] for c in running]),
            "current_meas_a": stats([f["drives"][i]["current_a"] for f in run_fb]),
            "torque_nm": stats([c["u_nm"][i] for c in running]),
            "feedback_missing_cycles": sum(1 for k in ks if k > 0 and state[k]["state"] != "stopped"
                                           and not fb[k]["drives"][i]["fresh"]),
        }
    want["timing.lateness_us"] = pct([tm[k]["lateness_us"] for k in ks])
    want["timing.compute_us"] = pct([tm[k]["compute_us"] for k in ks])
    want["timing.feedback_age_us"] = pct([fb[k]["drives"][i]["age_us"] for k in ks for i in range(4)
                                          if fb[k]["drives"][i]["fresh"]])
    want["timing.overruns"] = sum(1 for k in ks if tm[k]["overrun"])
    span = len(ks) * period
    rows = {(r["dir"], r["id"]): r for r in got["bus"]["ids"]}
    for key, d in ids.items():
        d = dict(d, rate_hz=d["frames"] / span)
        want[f"bus.ids.{key[0]}.{key[1]:#x}"] = d
    want["bus.load_percent"] = sum(d["bits"] for d in ids.values()) / (span * BITRATE) * 100
    want["bus.rx_crc_errors"] = sum(d["crc_errors"] for (dr, _), d in ids.items() if dr == "rx")
    want["bus.rx_foreign"] = sum(d["foreign"] for (dr, _), d in ids.items() if dr == "rx")
    want["bus.identifiers"] = len(ids)

    def lookup(key):
        if key.startswith("bus.ids."):
            _, _, dr, i = key.split(".")
            return rows.get((dr, int(i, 16)))
        if key == "bus.identifiers":
            return len(rows)
        v = got
        for p in key.split("."):
            v = v[int(p)] if isinstance(v, list) else v[p]
        return v

    passed = failed = 0

    def compare(name, w, g):
        nonlocal passed, failed
        if isinstance(w, dict):
            if not isinstance(g, dict):
                failed += 1
                print(f"FAIL {name}: missing", file=sys.stderr)
                return
            for k, v in w.items():
                compare(f"{name}.{k}", v, g.get(k))
            return
        if isinstance(w, int) and not isinstance(w, bool):
            ok = g == w
        else:
            ok = g is not None and abs(g - w) <= 1e-9 * max(abs(w), abs(g)) + 1e-12
        if ok:
            passed += 1
        else:
            failed += 1
            print(f"FAIL {name}: analyze {g!r}, Python {w!r}", file=sys.stderr)

    for key, w in want.items():
        compare(key, w, lookup(key))
    print(f"analysis check: {len(ks)} cycles, {len(ids)} identifiers; {passed} passed, {failed} failed")
    sys.exit(1 if failed else 0)


if __name__ == "__main__":
    main()
