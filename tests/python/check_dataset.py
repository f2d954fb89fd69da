"""The fleet dataset read by pyarrow (nobody here wrote it): every table reads with Hive
partitioning, its schema is the one docs/dataset.md documents (names and types, in order),
the cycles are the recording's as the Python mcap reader decodes them, the runs row holds
what `quartet analyze` wrote to metrics.json, and the dataset is no larger than the MCAP.

Usage: check_dataset.py DATASET RECORDING METRICS_JSON
"""
import json
import math
import re
import sys
from pathlib import Path

import pyarrow.dataset as ds

sys.path.insert(0, str(Path(__file__).parent))
import recording  # noqa: E402
from tally import Tally  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]
TYPES = {"uint16": "uint16", "uint64": "uint64", "int64": "int64", "float64": "double",
         "bool": "bool", "string": "string", "binary": "binary", "utf8": "string",
         "boolean": "bool"}


def documented():
    """Table → [(column, type)] as docs/dataset.md lists them."""
    tables, current = {}, None
    for line in (ROOT / "docs" / "dataset.md").read_text().splitlines():
        m = re.match(r"^## `(\w+)`", line)
        if m:
            current = tables.setdefault(m.group(1), [])
            continue
        m = re.match(r"^\| `(\w+)` \| (\w+) \|", line)
        if m and current is not None:
            current.append((m.group(1), TYPES[m.group(2)]))
    return tables


def main():
    dataset, rec_path, metrics_path = Path(sys.argv[1]), sys.argv[2], sys.argv[3]
    check = Tally()
    docs = documented()
    check(set(docs) == {"cycles", "events", "frames", "runs"}, f"docs/dataset.md tables {sorted(docs)}")
    tables = {}
    for name in ("runs", "cycles", "events", "frames"):
        d = ds.dataset(dataset / name, format="parquet", partitioning="hive")
        t = d.to_table()
        tables[name] = t
        cols = [(f.name, str(f.type)) for f in t.schema if f.name not in ("rig", "date", "run")]
        check(cols == docs[name], f"{name}: the schema is docs/dataset.md's"
              + ("" if cols == docs[name] else f": {[c for c in cols if c not in docs[name]]} vs {[c for c in docs[name] if c not in cols]}"))
        check({"rig", "date", "run"} <= set(t.schema.names), f"{name}: Hive partitions rig, date, run")
        check(t.num_rows > 0, f"{name}: {t.num_rows} rows")
    runs = tables["runs"].to_pylist()
    metrics = json.load(open(metrics_path))
    with open(rec_path, "rb") as f:
        reader = recording.reader(f)
        meta = {m.name: m.metadata for m in reader.iter_metadata()}["quartet"]
        states = [data for schema, channel, message, data in recording.messages(reader)
                  if channel.topic == "/control/state"]
    run_id = meta["run_id"]
    mine = [r for r in runs if r["run_id"] == run_id]
    check(len(mine) == 1, f"one runs row for run {run_id}")
    row = mine[0]
    check(row["run"] == run_id and row["rig"] == meta["rig"] and row["date"] == meta["start_utc"][:10],
          "the partition is the identity's rig, date and run")
    for key in ("host", "kernel", "commit", "config_sha256", "robot_sha256", "start_utc"):
        check(row[key] == meta[key], f"runs.{key} = metadata {key}")

    def flat(v, prefix, out):
        if isinstance(v, dict):
            for k, x in v.items():
                flat(x, f"{prefix}_{k}" if prefix else k, out)
        elif isinstance(v, list) and v and (prefix == "drives" or all(not isinstance(x, (dict, list)) for x in v)):
            for i, x in enumerate(v):
                flat(x, f"{prefix}_{i + 1}", out)
        elif isinstance(v, list):
            out[prefix + "_json"] = v
        else:
            out[prefix] = v
    want = {}
    flat(metrics, "", want)
    compared = 0
    for k, v in want.items():
        if k.startswith(("run_identity", "truth", "daemon_summary_identity")):
            continue
        got = row.get(k, "missing")
        if k.endswith("_json"):
            ok = json.loads(got) == v
        elif isinstance(v, float):
            ok = got == v or (math.isnan(v) and got is None)
        else:
            ok = got == v
        compared += 1
        if not ok:
            check(False, f"runs.{k} = {got!r}, metrics.json {v!r}")
    check(compared > 80, f"{compared} keys of metrics.json in the runs row, every one equal")
    # Cycles: the recording's own, as the Python mcap reader decodes them.
    cyc = tables["cycles"].filter(ds.field("run") == run_id).sort_by("k")
    check(cyc.num_rows == len(states), f"{cyc.num_rows} cycles = {len(states)} /control/state messages")
    ks = cyc.column("k").to_pylist()
    check(ks == [s["k"] for s in states], "cycle numbers in order")
    xr = cyc.column("x_ref_m").to_pylist()
    check(all(abs(a - s["reference"]["x"]) < 1e-7 for a, s in zip(xr, states)), "x_ref_m = the message's reference x")
    for i in range(4):
        got = cyc.column(f"counts{i + 1}").to_pylist()
        want_counts = [int(s["drives"][i].get("counts", 0)) for s in states]
        check(got == want_counts, f"counts{i + 1} = the message's drive {i + 1} counts")
    state_names = cyc.column("state").to_pylist()
    check(state_names[-1] == "stopped" and "running" in state_names, "states end in stopped")
    # The dataset as `quartet export` makes it by default (runs, cycles, events) is no larger
    # than the recording; the frames, asked for with --frames, are reported beside it (on a
    # 3 s demo the tables' fixed costs weigh; scripts/bench-export.sh measures 10 min and 1 h).
    run_files = [p for p in dataset.rglob("*.parquet") if f"run={run_id}" in str(p)]
    size = sum(p.stat().st_size for p in run_files if "/frames/" not in str(p))
    frames = sum(p.stat().st_size for p in run_files if "/frames/" in str(p))
    mcap = Path(rec_path).stat().st_size
    check(size <= mcap, f"the run's Parquet files without frames {size} bytes, the MCAP {mcap}")
    print(f"dataset: {len(runs)} runs, {tables['cycles'].num_rows} cycles, {tables['frames'].num_rows} frames; "
          f"this run {size} bytes of Parquet (+ {frames} of frames) for {mcap} of MCAP ({size / mcap:.2f}, "
          f"{(size + frames) / mcap:.2f} with frames)")
    check.finish(f"dataset check: {len(runs)} runs")


if __name__ == "__main__":
    main()
