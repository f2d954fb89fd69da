"""A quartet recording as the Python mcap package and its protobuf decoder read it (not our
code): each message as a plain dict, in every layout a recording may hold, decoded by the
schema in the file. Since 2026-12-18 one quartet.Cycle a cycle on /control/state holds the
state, the drives, the timing and the frames; it is yielded as the per-topic layout of
2026-12-15 had it (/control/state, /drive/feedback, /loop/timing, then its frames on
/can/rx and /can/tx), on stand-in channels. JSON before 2026-12-15, and /events,
/session/summary always. Frames are yielded one at a time, as the JSON recordings held them:
{"id", "data" (hex), "dlc", "extended", "k", "t_ns"}."""
import json
from collections import namedtuple

from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory

FRAME_TOPICS = ("/can/rx", "/can/tx")


def plain(m):
    """A decoded protobuf message as a dict: repeated fields as lists, bytes as bytes, an
    unset optional field or sub-message as None."""
    out = {}
    for fd in m.DESCRIPTOR.fields:
        v = getattr(m, fd.name)
        if fd.is_repeated:
            v = [plain(x) for x in v] if fd.message_type else list(v)
        elif fd.has_presence and not m.HasField(fd.name):
            v = None
        elif fd.message_type:
            v = plain(v)
        out[fd.name] = v
    return out


def normalized(topic, d):
    """The JSON recordings' keys on a protobuf message, so that one check reads both:
    /loop/timing in µs."""
    if topic == "/loop/timing" and "lateness_ns" in d:
        d["lateness_us"], d["compute_us"] = d["lateness_ns"] * 1e-3, d["compute_ns"] * 1e-3
    return d


# A stand-in for an mcap Channel: the topic a part of a quartet.Cycle had before.
Part = namedtuple("Part", "id topic message_encoding")


def monotonic_offset(rd):
    """CLOCK_REALTIME - CLOCK_MONOTONIC of the run (ns; since 2026-12-18): a cycle's log time
    less it is the loop's planned wake-up."""
    meta = {m.name: m.metadata for m in rd.iter_metadata()}
    v = meta["quartet"].get("monotonic_offset_ns")
    return None if v is None else int(v)


def torque_per_amp(rd):
    """The drives' torque per ampere (N m/A at the joint) the recording names (since
    2026-12-18; None before, whose recordings hold the commanded currents)."""
    meta = {m.name: m.metadata for m in rd.iter_metadata()}
    v = meta["quartet"].get("torque_per_amp_nm_per_a")
    return None if v is None else float(v)


def frame_dict(f, k, t_ns):
    return {"id": f["id"], "data": f["data"].hex().upper(), "dlc": len(f["data"]),
            "extended": f["extended"], "k": k, "t_ns": t_ns}


def cycle_parts(channel, message, d, per_amp, offset):
    """A quartet.Cycle's parts as (channel, dict): the state (with the commanded currents
    u_nm / per_amp when per_amp is given, the time in Running in s), the feedback (currents
    in A beside the mA), the timing, and the frames (their times back to the ns when the
    monotonic offset is given, else None)."""
    state = dict(d)
    state["t_run_s"] = d["t_run_us"] * 1e-6
    if per_amp is not None:
        state["i_cmd_a"] = [u / per_amp for u in d["u_nm"]]
    yield Part(channel.id, "/control/state", "protobuf"), state
    drives = [dict(x, current_a=x["current_ma"] * 1e-3) for x in d["drives"]]
    for x in drives:
        # A fresh drive's age, where the message leaves it out, is its frame's: -dt_ns of
        # the last frame in rx with its feedback identifier 0x180 + node.
        if x["age_us"] is None and x["fresh"]:
            own = [f for f in d["rx"] if f["id"] == 0x180 + x["node"] and not f["extended"]
                   and f["cycles_before"] == 0]
            x["age_us"] = -own[-1]["dt_ns"] * 1e-3 if own else None
    yield Part(channel.id, "/drive/feedback", "protobuf"), {"k": d["k"], "drives": drives}
    yield Part(channel.id, "/loop/timing", "protobuf"), {
        "k": d["k"], "lateness_ns": d["lateness_ns"], "compute_ns": d["compute_ns"],
        "overrun": d["overrun"], "lateness_us": d["lateness_ns"] * 1e-3,
        "compute_us": d["compute_ns"] * 1e-3}
    planned = None if offset is None else message.log_time - offset
    for topic, key in (("/can/rx", "rx"), ("/can/tx", "tx")):
        for f in d[key]:
            t = None if planned is None else planned + f["dt_ns"]
            yield Part(channel.id, topic, "protobuf"), frame_dict(f, d["k"] - f["cycles_before"], t)


def reader(f):
    """make_reader with the protobuf decoder."""
    return make_reader(f, decoder_factories=[DecoderFactory()])


def messages(rd, per_amp=None, offset=None, **kw):
    """(schema, channel, message, dict) for every message (every frame of a batch, every
    part of a cycle) of `rd.iter_messages(**kw)`; `message` is the MCAP message the dict
    came from. `per_amp`: the torque per ampere, for a cycle's commanded currents; `offset`:
    the monotonic offset, for its frames' times."""
    factory = DecoderFactory()
    decoders = {}
    topics = kw.pop("topics", None)
    if topics is not None:
        # A cycle's parts are asked for by their old topics: /control/state holds them all.
        old = {"/drive/feedback", "/loop/timing", "/can/rx", "/can/tx"}
        kw["topics"] = sorted(set(topics) | ({"/control/state"} if old & set(topics) else set()))
    for schema, channel, message in rd.iter_messages(**kw):
        if channel.message_encoding == "json":
            d = json.loads(message.data)
        else:
            dec = decoders.get(channel.id)
            if dec is None:
                dec = decoders[channel.id] = factory.decoder_for(channel.message_encoding, schema)
            d = normalized(channel.topic, plain(dec(message.data)))
        if schema is not None and schema.name == "quartet.Cycle":
            for part, p in cycle_parts(channel, message, d, per_amp, offset):
                if topics is None or part.topic in topics:
                    yield schema, part, message, p
        elif channel.topic in FRAME_TOPICS and "frames" in d:
            for f in d["frames"]:
                yield schema, channel, message, frame_dict(f, f["k"], f["t_ns"])
        else:
            yield schema, channel, message, d
