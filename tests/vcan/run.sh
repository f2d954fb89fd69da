#!/usr/bin/env bash
# The vcan suite: the test binaries of tests/ built with --features vcan, run against real
# kernel SocketCAN while candump records vcan0, then the capture checked with cantools.
#
# Where the host kernel has vcan (and we are root, or vcan0/vcan1/vcan2 exist), it runs
# directly. Where the kernel has no SocketCAN at all, it boots a stock Debian kernel under
# qemu with virtme-ng and runs the same binaries inside (about 30 s to boot). Missing tools
# are installed when running as root; otherwise it says what to install and reports the
# suite as SKIPPED.
#
# Usage: tests/vcan/run.sh            (results and logs in target/vcan/)
set -euo pipefail
root=$(cd "$(dirname "$0")/../.." && pwd)
cd "$root"
source scripts/python-env.sh
out="$root/target/vcan"
rm -rf "$out" && mkdir -p "$out"

echo "== vcan: building the binaries and the test binaries (--features vcan)"
cargo build -q --release -p quartet -p quartet-plantsim
export QUARTET_BIN_DIR="$root/target/release"
bins=$(cargo test -q -p quartet-tests --features vcan --no-run --message-format=json 2>/dev/null \
  | "$QUARTET_PY" -c '
import json, sys
for line in sys.stdin:
    m = json.loads(line)
    if m.get("reason") == "compiler-artifact" and m.get("executable") and m["target"]["name"].startswith("vcan"):
        print(m["executable"])')
[ -n "$bins" ] || { echo "vcan: no test binaries were built" >&2; exit 1; }
printf '%s\n' $bins > "$out/binaries"
# The offline bounds of the HIL test, computed natively (the VM's CPU is ~10x slower).
"$QUARTET_BIN_DIR/quartet" experiment fig9 --json --out "$out" > "$out/fig9.json"

host_has_can() {
  "$QUARTET_PY" -c 'import socket; socket.socket(socket.AF_CAN, socket.SOCK_RAW, socket.CAN_RAW).close()' 2>/dev/null
}

skip() {
  echo "!! vcan suite SKIPPED: $1"
  echo "!! to run it: $2"
  echo "vcan: SKIPPED (0 tests ran)"
  exit 0
}

if host_has_can && { [ "$(id -u)" = 0 ] || ip link show vcan0 >/dev/null 2>&1; }; then
  echo "== vcan: the host kernel has SocketCAN: running directly"
  exec bash tests/vcan/inside.sh "$out" "$QUARTET_PY"
fi

if host_has_can; then
  skip "the kernel has SocketCAN but vcan0 does not exist and we are not root" \
       "sudo modprobe vcan && for i in \$(seq 0 11); do sudo ip link add vcan\$i type vcan; done && for i in 0 \$(seq 2 11); do sudo ip link set up vcan\$i; done"
fi

echo "== vcan: this kernel has no SocketCAN (AF_CAN): running the suite inside a virtme-ng VM"
need_apt=()
command -v qemu-system-x86_64 >/dev/null || need_apt+=(qemu-system-x86)
command -v candump >/dev/null || need_apt+=(can-utils)
[ -e /bin/busybox ] && file -L /bin/busybox 2>/dev/null | grep -q static || dpkg -s busybox-static >/dev/null 2>&1 || need_apt+=(busybox-static)
ls /boot/vmlinuz-* >/dev/null 2>&1 || need_apt+=(linux-image-amd64)
vng="$root/target/pyenv/bin/vng"
[ -x "$vng" ] || vng=$(command -v vng || true)
if [ ${#need_apt[@]} -gt 0 ] || [ -z "$vng" ]; then
  if [ "$(id -u)" != 0 ]; then
    skip "missing ${need_apt[*]} ${vng:+}${vng:-virtme-ng}" \
         "sudo apt-get install qemu-system-x86 linux-image-amd64 can-utils busybox-static && pip install virtme-ng"
  fi
  if [ ${#need_apt[@]} -gt 0 ]; then
    echo "== vcan: installing ${need_apt[*]}"
    apt-get update -q >/dev/null
    DEBIAN_FRONTEND=noninteractive apt-get install -y -q "${need_apt[@]}" >/dev/null
  fi
  if [ -z "$vng" ]; then
    echo "== vcan: installing virtme-ng"
    "$QUARTET_PY" -m pip install -q --disable-pip-version-check virtme-ng
    vng="$root/target/pyenv/bin/vng"
  fi
fi
kernel=$(ls /boot/vmlinuz-* | sort -V | tail -n 1)
echo "== vcan: booting $kernel (software emulation, ~30 s)"
t0=$(date +%s)
set +e
timeout 1200 "$vng" --disable-kvm --run "$kernel" --user root --rwdir "$out" \
  --exec "QUARTET_BIN_DIR=$QUARTET_BIN_DIR bash $root/tests/vcan/inside.sh $out $QUARTET_PY" > "$out/vm.log" 2>&1
rc=$?
set -e
cat "$out/vm.log"
echo "== vcan: VM finished in $(( $(date +%s) - t0 )) s with exit code $rc"
exit $rc
