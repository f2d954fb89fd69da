# Sourced by the Spark checks: a Java 17 runtime (as root on Debian, installed with apt when
# missing) and a virtualenv under target/sparkenv with pyspark (fleet/spark/requirements.txt).
# Exports QUARTET_SPARK_PY, its interpreter.
quartet_root=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
java_major() { java -version 2>&1 | sed -n 's/.*version "\([0-9]*\).*/\1/p' | head -n 1; }
if ! command -v java >/dev/null || [ "$(java_major)" -lt 17 ] 2>/dev/null; then
  if [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null; then
    echo "== java: installing openjdk-17-jre-headless (Spark's runtime)"
    timeout 600 apt-get install -y -q --no-install-recommends openjdk-17-jre-headless >/dev/null \
      || { timeout 300 apt-get update -q >/dev/null && timeout 600 apt-get install -y -q --no-install-recommends openjdk-17-jre-headless >/dev/null; }
  else
    echo "error: Spark needs a Java 17 runtime: install openjdk-17-jre-headless (or run as root)" >&2
    return 1 2>/dev/null || exit 1
  fi
fi
spark_venv="$quartet_root/target/sparkenv"
spark_req="$quartet_root/fleet/spark/requirements.txt"
if [ ! -x "$spark_venv/bin/python" ] || ! cmp -s "$spark_req" "$spark_venv/.requirements"; then
  echo "== python: creating $spark_venv with $(grep -v "^#" "$spark_req" | tr "\n" " ")"
  python3 -m venv "$spark_venv"
  timeout 900 "$spark_venv/bin/python" -m pip install -q --disable-pip-version-check -r "$spark_req"
  cp "$spark_req" "$spark_venv/.requirements"
fi
export QUARTET_SPARK_PY="$spark_venv/bin/python"
export PYTHONDONTWRITEBYTECODE=1
