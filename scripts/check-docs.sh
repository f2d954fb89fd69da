#!/usr/bin/env bash
# The README and docs/ against the program: every runnable block runs, every quoted output
# is still printed, every relative link resolves, README.md within its length, the
# deployment steps the systemd unit's (tests/python/check_docs.py says what exactly).
# Usage: scripts/check-docs.sh [BIN_DIR]   (default target/debug: quartet, quartet-plantsim, quartet-fleet)
set -euo pipefail
cd "$(dirname "$0")/.."
case "${1:-}" in
  -h | --help) sed -n '2,6p' "$0" | sed 's/^# \{0,1\}//'; exit 0 ;;
esac
exec "${QUARTET_PY:-python3}" tests/python/check_docs.py "${1:-target/debug}"
