"""Reads a quartet recording into pandas: the controller state per cycle, and the observed
tracking error while running. Usage: python read_recording.py run.mcap
(pip install mcap mcap-protobuf-support pandas; since 2026-12-18 a row also holds the drives, the
timing and the frames; recordings before 2026-12-15 are JSON: json.loads(m.data))"""
import sys, pandas as pd
from google.protobuf.json_format import MessageToDict
from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory

with open(sys.argv[1], "rb") as f:
    msgs = make_reader(f, decoder_factories=[DecoderFactory()]).iter_decoded_messages(topics=["/control/state"])
    rows = [MessageToDict(m, preserving_proto_field_name=True, always_print_fields_with_no_presence=True) for *_, m in msgs]
df = pd.json_normalize(rows).astype({"k": int}).set_index("k")  # columns: reference.x, estimate.x, error_mm, u_nm, ...
run = df[df.state == "running"]
print(f"{len(run)} running cycles, RMS error {(run.error_mm ** 2).mean() ** 0.5:.4f} mm, max {run.error_mm.max():.4f} mm")
