#!/usr/bin/env bash
# The vcan suite: the test binaries of tests/ built with --features vcan, run against real
# kernel SocketCAN while candump records the checked interfaces (inside.sh), then the
# captures checked with cantools and against the HIL recordings (report.sh).
#
# Where the host kernel has vcan (and we are root, or vcan0/vcan1/vcan2 exist), it runs
# directly. Where the kernel has no SocketCAN at all, it boots a stock Debian kernel under
# qemu with virtme-ng and runs the same binaries inside (about 30 s to boot). Missing tools
# are installed when running as root; otherwise it says what to install and reports the
# suite as SKIPPED.
#
# Every test runs as a process of its own with a deadline (QUARTET_VCAN_TEST_TIMEOUT_S,
# default 420 s), two at a time (QUARTET_VCAN_JOBS); the VM as a whole has
# QUARTET_VCAN_VM_LIMIT_S (default 1200 s): if it hits, the results so far are kept and
# the test that was running is named. QUARTET_VCAN_ONLY=REGEX runs only matching tests.
#
# Usage: tests/vcan/run.sh            (results and logs in target/vcan/)
set -euo pipefail
root=$(cd "$(dirname "$0")/../.." && pwd)
cd "$root"
source scripts/python-env.sh
out="$root/target/vcan"
rm -rf "$out" && mkdir -p "$out"

echo "== vcan: building the test binaries (--features vcan) and the binaries (debug profile)"
# The workspace's feature set (as clippy and cargo test build it), so that nothing but
# quartet-tests is compiled again; the binaries of target/debug are the ones under test.
bins=$(cargo test -q --workspace --features "${QUARTET_VCAN_FEATURES:-quartet-tests/vcan}" --no-run --message-format=json 2>"$out/build.log" \
  | "$QUARTET_PY" -c '
import json, sys
for line in sys.stdin:
    m = json.loads(line)
    if m.get("reason") == "compiler-artifact" and m.get("executable") and m["target"]["name"].startswith("vcan"):
        print(m["executable"])')
export QUARTET_BIN_DIR="$root/target/debug"
[ -n "$bins" ] || { cat "$out/build.log" >&2; echo "vcan: no test binaries were built" >&2; exit 1; }
printf '%s\n' $bins > "$out/binaries"
# Their tests, listed here: on the VM's emulated CPU starting each binary to list its tests
# took most of a minute.
for bin in $bins; do
  "$bin" --list --format terse 2>/dev/null | sed -n 's/: test$//p' | sed "s|^|$bin\t|"
done > "$out/tests.tsv"
# The HIL tests' references, the same runs in one process, computed natively (the VM's
# CPU is ~10x slower): vcan_hil.rs reads demo-<profile>-<controller>.txt.
for p in quartet cia402; do
  for c in psd-projection gpc gpc-incremental; do
    "$QUARTET_BIN_DIR/quartet" demo --lockstep --duration 3 --controller "$c" --profile "$p" \
      > /dev/null 2> "$out/demo-$p-$c.txt" || { cat "$out/demo-$p-$c.txt" >&2; exit 1; }
  done
done
# The CiA 402 run through canopen's LocalNodes (vcan_plantsim.rs) and the 5 % TPDO loss
# drill's run without loss (vcan_cia402_drills.rs), each in one process.
"$QUARTET_BIN_DIR/quartet" demo --lockstep --duration 0.5 --profile cia402 \
  > /dev/null 2> "$out/demo-cia402-localnodes.txt" || { cat "$out/demo-cia402-localnodes.txt" >&2; exit 1; }
"$QUARTET_BIN_DIR/quartet" demo --lockstep --duration 1 --profile cia402 --seed 20 \
  > /dev/null 2> "$out/demo-cia402-drill-loss.txt" || { cat "$out/demo-cia402-drill-loss.txt" >&2; exit 1; }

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
  bash tests/vcan/inside.sh "$out" "$QUARTET_PY"
  exec bash tests/vcan/report.sh "$out" "$QUARTET_PY"
fi

if host_has_can; then
  skip "the kernel has SocketCAN but vcan0 does not exist and we are not root" \
       "sudo modprobe vcan && for i in \$(seq 0 37); do sudo ip link add vcan\$i type vcan; done && for i in 0 \$(seq 2 37); do sudo ip link set up vcan\$i; done"
fi

echo "== vcan: this kernel has no SocketCAN (AF_CAN): running the suite inside a virtme-ng VM"
need_apt=()
command -v qemu-system-x86_64 >/dev/null || need_apt+=(qemu-system-x86)
command -v candump >/dev/null || need_apt+=(can-utils)
[ -e /bin/busybox ] && file -L /bin/busybox 2>/dev/null | grep -q static || dpkg -s busybox-static >/dev/null 2>&1 || need_apt+=(busybox-static)
ls /boot/vmlinuz-* >/dev/null 2>&1 || need_apt+=(linux-image-amd64)
virtme_ng_version=1.42 # the version this suite is tested with
vng="$root/target/pyenv/bin/vng"
[ -x "$vng" ] || vng=$(command -v vng || true)
if [ ${#need_apt[@]} -gt 0 ] || [ -z "$vng" ]; then
  if [ "$(id -u)" != 0 ]; then
    skip "missing ${need_apt[*]} ${vng:+}${vng:-virtme-ng}" \
         "sudo apt-get install qemu-system-x86 linux-image-amd64 can-utils busybox-static && pip install virtme-ng==$virtme_ng_version"
  fi
  if [ ${#need_apt[@]} -gt 0 ]; then
    echo "== vcan: installing ${need_apt[*]}"
    apt-get update -q >/dev/null
    DEBIAN_FRONTEND=noninteractive apt-get install -y -q "${need_apt[@]}" >/dev/null
  fi
  if [ -z "$vng" ]; then
    echo "== vcan: installing virtme-ng"
    "$QUARTET_PY" -m pip install -q --disable-pip-version-check "virtme-ng==$virtme_ng_version"
    vng="$root/target/pyenv/bin/vng"
  fi
fi
kernel=$(ls /boot/vmlinuz-* | sort -V | tail -n 1)
limit=${QUARTET_VCAN_VM_LIMIT_S:-1200}
echo "== vcan: booting $kernel (software emulation, ~30 s; limit $limit s)"
t0=$(date +%s)
pass_env="QUARTET_BIN_DIR=$QUARTET_BIN_DIR"
for v in QUARTET_VCAN_JOBS QUARTET_VCAN_TEST_TIMEOUT_S QUARTET_VCAN_ONLY; do
  [ -n "${!v:-}" ] && pass_env+=" $v='${!v}'"
done
# vng starts virtme-run, which pip put beside it.
export PATH="$(dirname "$vng"):$PATH"
set +e
# The VM's console streams into vm.log and, line by line, here.
: > "$out/vm.log"
timeout -k 10 "$limit" "$vng" --disable-kvm --run "$kernel" --user root --rwdir "$out" \
  --exec "$pass_env bash $root/tests/vcan/inside.sh $out $QUARTET_PY" > "$out/vm.log" 2>&1 &
vm=$!
tail -n +1 -f "$out/vm.log" --pid=$vm &
tailer=$!
wait $vm
rc=$?
wait $tailer
set -e
if [ $rc = 124 ] || [ $rc = 137 ]; then
  echo "!! vcan: the VM hit its limit of $limit s and was stopped; running then:"
  for f in "$out"/running/*; do
    [ -e "$f" ] && echo "!!   $(basename "$f") (for $(( $(date +%s) - $(stat -c %Y "$f") )) s)"
  done
fi
echo "== vcan: VM finished in $(( $(date +%s) - t0 )) s with exit code $rc"
set +e
bash tests/vcan/report.sh "$out" "$QUARTET_PY"
r=$?
[ $rc = 0 ] || r=1
exit $r
