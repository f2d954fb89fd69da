"""Reads a quartet recording into pandas: the controller state per cycle, and the observed
tracking error while running. Usage: python read_recording.py run.mcap"""
import json, sys
import pandas as pd
from mcap.reader import make_reader

with open(sys.argv[1], "rb") as f:
    rows = [json.loads(m.data) for _, _, m in make_reader(f).iter_messages(topics=["/control/state"])]
df = pd.json_normalize(rows).set_index("k")      # columns: reference.x, estimate.x, error_mm, u_nm, ...
run = df[df.state == "running"]
print(f"{len(run)} running cycles, RMS error {(run.error_mm ** 2).mean() ** 0.5:.4f} mm, max {run.error_mm.max():.4f} mm")
