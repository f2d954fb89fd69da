"""The fleet's reports timed on DataFusion (`quartet-fleet fleet DIR REPORT --csv`, a process
each, as a user runs it) and on DuckDB (the same SQL of fleet/sql/, in process), each the
median of --repeat runs, on each dataset given; prints a table and the ratios.

Usage: bench_fleet.py QUARTET_FLEET --repeat N DATASET...
"""
import argparse
import statistics
import subprocess
import sys
import time
from pathlib import Path

import duckdb

ROOT = Path(__file__).resolve().parents[2]
SQL = ROOT / "fleet" / "sql"
REPORTS = [  # (name, quartet fleet arguments, SQL file, placeholders)
    ("runs", ["runs"], "runs", {}),
    ("kpi", ["kpi"], "kpi", {}),
    ("trend", ["trend", "--kpi", "rms_mm"], "trend", {"kpi": "rms_mm"}),
    ("trend --drives", ["trend", "--drives"], "drives", {}),
    ("regress", ["regress", "--baseline", "bench", "--candidate", "bench"], "regress",
     {"kpi": "rms_mm", "baseline": "bench", "candidate": "bench"}),
    ("lateness", ["lateness"], "lateness", {}),
    ("errors", ["errors"], "errors", {}),
]


def sub(text, values):
    for k, v in {"runs_filter": "TRUE", **values}.items():
        text = text.replace("${" + k + "}", v)
    return text


def duck(ds):
    con = duckdb.connect()
    for t in ("runs", "cycles", "events"):
        con.execute(f"CREATE VIEW {t} AS SELECT * FROM read_parquet('{ds}/{t}/**/*.parquet', "
                    "hive_partitioning = true, hive_types_autocast = false, union_by_name = true)")
    for v in ("kpi_runs", "drive_runs"):
        con.execute(f"CREATE VIEW {v} AS {sub((SQL / (v + '.sql')).read_text(), {})}")
    return con


def timed(f, repeat):
    out = []
    rows = None
    for _ in range(repeat):
        t0 = time.perf_counter()
        rows = f()
        out.append(time.perf_counter() - t0)
    return statistics.median(out), rows


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("fleet")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("datasets", nargs="+")
    a = ap.parse_args()
    print(f"{'dataset':<12} {'report':<16} {'rows':>6} {'DataFusion s':>13} {'DuckDB s':>9} {'ratio':>6}")
    worst = 0.0
    slowest = 0.0
    for ds in a.datasets:
        con = duck(ds)
        label = Path(ds).name
        for name, args, file, values in REPORTS:
            def df():
                p = subprocess.run([a.fleet, "fleet", ds, *args, "--csv"], capture_output=True,
                                   text=True)
                if p.returncode not in (0, 1):
                    sys.exit(f"quartet fleet {name}: {p.stderr.strip()}")
                return p.stdout.count("\n") - 1
            text = sub((SQL / (file + ".sql")).read_text(), values)
            t_df, rows = timed(df, a.repeat)
            t_dk, dk_rows = timed(lambda: len(con.execute(text).fetchall()), a.repeat)
            if rows != dk_rows:
                sys.exit(f"{name}: DataFusion {rows} rows, DuckDB {dk_rows}")
            ratio = t_df / t_dk
            worst = max(worst, ratio)
            slowest = max(slowest, t_df)
            print(f"{label:<12} {name:<16} {rows:>6} {t_df:>13.3f} {t_dk:>9.3f} {ratio:>6.2f}")
    print(f"slowest DataFusion report {slowest:.2f} s; largest ratio DataFusion / DuckDB {worst:.2f}")


if __name__ == "__main__":
    main()
