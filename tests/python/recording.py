"""A quartet recording as the Python mcap package and its protobuf decoder read it (not our
code): each message as a plain dict, in both encodings a recording may hold (the per-cycle
topics are protobuf since 2026-12-15, decoded by the schema in the file; JSON before, and
/events, /session/summary always). The frame batches of /can/rx and /can/tx are yielded one
frame at a time, as the JSON recordings held them: {"id", "data" (hex), "dlc", "extended",
"k", "t_ns"}."""
import json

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


def reader(f):
    """make_reader with the protobuf decoder."""
    return make_reader(f, decoder_factories=[DecoderFactory()])


def messages(rd, **kw):
    """(schema, channel, message, dict) for every message (every frame of a batch) of
    `rd.iter_messages(**kw)`; `message` is the MCAP message the dict came from."""
    factory = DecoderFactory()
    decoders = {}
    for schema, channel, message in rd.iter_messages(**kw):
        if channel.message_encoding == "json":
            d = json.loads(message.data)
        else:
            dec = decoders.get(channel.id)
            if dec is None:
                dec = decoders[channel.id] = factory.decoder_for(channel.message_encoding, schema)
            d = normalized(channel.topic, plain(dec(message.data)))
        if channel.topic in FRAME_TOPICS and "frames" in d:
            for f in d["frames"]:
                yield schema, channel, message, {
                    "id": f["id"], "data": f["data"].hex().upper(), "dlc": len(f["data"]),
                    "extended": f["extended"], "k": f["k"], "t_ns": f["t_ns"]}
        else:
            yield schema, channel, message, d
