"""Spark agrees with DataFusion: a campaign of 60 runs on 3 rigs made by the Spark campaign job
(local mode, two executor threads), the committed recordings of two older builds exported beside
it, then every standard report computed by `quartet fleet --json` (DataFusion) and by the Spark
job (the same SQL, fleet/sql/), row by row: counts and text exactly, numbers to 1e-9 relative.

Usage: check_spark.py WORKDIR BIN_DIR   (BIN_DIR holds quartet and quartet-fleet)
"""

import json
import math
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "fleet" / "spark"))
import quartet_spark  # noqa: E402

from tally import Tally  # noqa: E402

GRID = """name = "spark"
duration_s = 0.5
robot_seed = [1, 2, 3, 4, 5, 6, 7, 8, 9, 10]
[grid]
controller = ["gpc", "psd-projection"]
"rig.name" = ["rig-a", "rig-b", "rig-c"]
"""

REL = 1e-9


def same(a, b):
    if a is None or b is None:
        return a is None and b is None
    if isinstance(a, bool) or isinstance(b, bool):
        return a is b or a == b
    if isinstance(a, (int, float)) and isinstance(b, (int, float)):
        if isinstance(a, int) and isinstance(b, int):
            return a == b
        return math.isclose(a, b, rel_tol=REL, abs_tol=1e-300)
    return a == b


def main():
    work, bins = Path(sys.argv[1]), Path(sys.argv[2])
    fleet_bin = str((bins / "quartet-fleet").resolve())
    check = Tally()
    work.mkdir(parents=True, exist_ok=True)
    ds = work / "dataset"
    grid = work / "grid.toml"
    grid.write_text(GRID)

    # The campaign on Spark's executors.
    t0 = time.time()
    rc = quartet_spark.main(["--master", "local[2]", "campaign", str(grid), "--dataset", str(ds),
                             "--quartet-fleet", fleet_bin, "--partitions", "4"])
    check(rc == 0, f"the Spark campaign job ran every point (exit {rc})")
    listed = subprocess.run([fleet_bin, "campaign", str(grid), "--list"], capture_output=True,
                            text=True, check=True).stdout.split("\n")
    keys = sorted(l.split(" ")[0] for l in listed if l.strip())
    check(len(keys) == 60, f"{len(keys)} points in the grid")
    again = subprocess.run([fleet_bin, "campaign", str(grid), "--dataset", str(ds)],
                           capture_output=True, text=True)
    check(again.returncode == 0 and "60/60 runs (60 skipped," in again.stderr,
          f"quartet campaign after the Spark job skips all 60 points: {again.stderr.strip()[-120:]}")
    print(f"spark campaign: {len(keys)} points in {time.time() - t0:.1f} s")

    # Recordings of two older builds (f082af7, 5fb7976): another software version.
    fixtures = sorted(str(p) for p in (ROOT / "tests" / "fixtures").glob("*/*.mcap"))
    subprocess.run([fleet_bin, "export", *fixtures, "--dataset", str(ds)], check=True,
                   capture_output=True)

    reports = [
        ("runs", {}), ("kpi", {}), ("trend", {"kpi": "rms_mm"}), ("trend", {"kpi": "motor_load"}),
        ("drives", {}), ("lateness", {}), ("errors", {}),
        ("regress", {"kpi": "rms_mm", "baseline": "unknown", "candidate": "spark"}),
    ]
    spark = quartet_spark.session("local[2]")
    try:
        quartet_spark.register(spark, str(ds))
        runs = quartet_spark.rows(spark, "SELECT rig, version, commit FROM runs")
        rigs = {r["rig"] for r in runs}
        builds = {(r["version"], r["commit"]) for r in runs}
        check(len(runs) >= 60 and len(rigs) >= 3 and len(builds) >= 2,
              f"{len(runs)} runs from {len(rigs)} rigs and {len(builds)} builds")
        compared = 0
        for name, opts in reports:
            args = ["fleet", str(ds)]
            if name == "drives":
                args += ["trend", "--drives"]
            else:
                args += [name]
            if name == "trend":
                args += ["--kpi", opts["kpi"]]
            if name == "regress":
                args += ["--kpi", opts["kpi"], "--baseline", opts["baseline"], "--candidate",
                         opts["candidate"], "--max-ratio", "1e9"]
            df = subprocess.run([fleet_bin, *args, "--json"], capture_output=True, text=True)
            check(df.returncode == 0, f"quartet fleet {' '.join(args[2:])}: exit {df.returncode} {df.stderr.strip()}")
            want = [json.loads(l) for l in df.stdout.splitlines() if l.strip()]
            got = quartet_spark.rows(spark, quartet_spark.report_sql(
                name, opts.get("kpi", "rms_mm"), opts.get("baseline"), opts.get("candidate")))
            label = name + (f" {opts['kpi']}" if name == "trend" else "")
            check(len(got) == len(want) and len(want) > 0,
                  f"{label}: {len(want)} rows from DataFusion, {len(got)} from Spark")
            for i, (w, g) in enumerate(zip(want, got)):
                check(list(w) == list(g), f"{label} row {i}: columns {list(w)} = {list(g)}")
                for k in w:
                    compared += 1
                    if not same(w[k], g.get(k)):
                        check(False, f"{label} row {i} {k}: DataFusion {w[k]!r}, Spark {g.get(k)!r}")
        check(compared > 1000, f"{compared} values compared")
        print(f"spark reports: {compared} values of {len(reports)} reports compared, DataFusion against Spark")
    finally:
        spark.stop()
    check.finish(f"spark check: {len(reports)} reports")


if __name__ == "__main__":
    main()
