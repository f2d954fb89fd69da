# Sourced by the test scripts: a virtualenv under target/ with the Python packages of the
# independent cross-checks (cantools, python-can, mcap). Exports QUARTET_PY, the absolute
# path of its interpreter (the VM calls it by that path: the host tree is visible there).
quartet_root=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
venv="$quartet_root/target/pyenv"
req="$quartet_root/tests/python/requirements.txt"
if [ ! -x "$venv/bin/python" ] || ! cmp -s "$req" "$venv/.requirements"; then
  echo "== python: creating $venv with $(grep -v "^#" "$req" | tr "\n" " ")"
  python3 -m venv "$venv"
  "$venv/bin/python" -m pip install -q --disable-pip-version-check -r "$req"
  cp "$req" "$venv/.requirements"
fi
export QUARTET_PY="$venv/bin/python"
export PYTHONDONTWRITEBYTECODE=1
