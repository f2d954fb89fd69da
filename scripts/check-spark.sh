#!/usr/bin/env bash
# Spark agrees with DataFusion (tests/python/check_spark.py): a 60-run campaign made by the
# Spark campaign job in local mode, every standard report by both engines, compared.
# Usage: scripts/check-spark.sh BIN_DIR   (BIN_DIR holds quartet and quartet-fleet)
set -euo pipefail
cd "$(dirname "$0")/.."
bins=${1:?usage: scripts/check-spark.sh BIN_DIR}
source scripts/spark-env.sh
work=target/test-logs/spark
rm -rf "$work"
"$QUARTET_SPARK_PY" tests/python/check_spark.py "$work" "$bins"
