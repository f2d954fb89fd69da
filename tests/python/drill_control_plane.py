"""The control plane's load drill (issue 29): each round starts `quartet demo --lockstep
--socket S --live 127.0.0.1:P`, puts 100 idle, 100 slowloris and 100 garbage clients on the
operator socket and 100 on the live view (idle connections and handshakes left unfinished),
then sends `quartet ctl safe-stop` and times its answer; the daemon's peak resident memory
(VmHWM) is read under that load. Written with nothing of quartet's but its command line.

usage: drill_control_plane.py QUARTET OUTDIR ROUNDS

Prints one line per round and a summary; exit 1 unless every safe-stop was answered within
100 ms and every daemon ended in its safe-stop.
"""
import os
import socket
import statistics
import subprocess
import sys
import threading
import time

CROWD = 100  # of each kind
BOUND_MS = 100.0


def hostile(sock_path, port, stop):
    """The crowd: returns the threads and sockets to end."""
    held = []

    def connect_unix():
        s = socket.socket(socket.AF_UNIX)
        s.connect(sock_path)
        return s

    for _ in range(CROWD):  # idle: connected, sending nothing
        held.append(connect_unix())
    for _ in range(CROWD):  # live view: TCP connected, no handshake, or half of one
        s = socket.create_connection(("127.0.0.1", port))
        s.sendall(b"GET / HTTP/1.1\r\nHost: x\r\n")
        held.append(s)

    def slowloris():
        s = connect_unix()
        while not stop.is_set():
            try:
                s.sendall(b"{")
            except OSError:
                try:
                    s.close()
                    s = connect_unix()
                except OSError:
                    pass
            stop.wait(0.5)
        s.close()

    def garbage():
        s = connect_unix()
        while not stop.is_set():
            try:
                s.sendall(b"\x00garbage{]}\n" * 64)
                s.recv(65536)
            except OSError:
                try:
                    s.close()
                    s = connect_unix()
                except OSError:
                    stop.wait(0.01)
        s.close()

    threads = [threading.Thread(target=slowloris, daemon=True) for _ in range(CROWD)]
    threads += [threading.Thread(target=garbage, daemon=True) for _ in range(CROWD)]
    for t in threads:
        t.start()
    return threads, held


def vm_hwm_kib(pid):
    with open(f"/proc/{pid}/status") as f:
        for line in f:
            if line.startswith("VmHWM:"):
                return int(line.split()[1])
    return -1


def free_port():
    s = socket.socket()
    s.bind(("127.0.0.1", 0))
    p = s.getsockname()[1]
    s.close()
    return p


def round_(quartet, out, i):
    sock_path = os.path.join(out, f"ctl-{i}.sock")
    port = free_port()
    err = open(os.path.join(out, f"demo-{i}.err"), "w")
    demo = subprocess.Popen([quartet, "demo", "--lockstep", "--socket", sock_path,
                             "--live", f"127.0.0.1:{port}"], stderr=err)
    t0 = time.monotonic()
    while time.monotonic() - t0 < 30:
        r = subprocess.run([quartet, "ctl", "--socket", sock_path, "status"],
                           capture_output=True, text=True, timeout=30)
        if r.returncode == 0 and r.stdout.startswith("state running"):
            break
        time.sleep(0.05)
    else:
        demo.kill()
        return None, None, "never running", None
    t = time.monotonic()
    q = subprocess.run([quartet, "ctl", "--socket", sock_path, "status"],
                       capture_output=True, text=True, timeout=30)
    quiet_ms = (time.monotonic() - t) * 1e3 if q.returncode == 0 else None
    stop = threading.Event()
    threads, held = hostile(sock_path, port, stop)
    time.sleep(0.5)  # the crowd settled, every connection older than the grace
    hwm = vm_hwm_kib(demo.pid)
    t = time.monotonic()
    r = subprocess.run([quartet, "ctl", "--socket", sock_path, "safe-stop"],
                       capture_output=True, text=True, timeout=30)
    ms = (time.monotonic() - t) * 1e3
    answered = r.returncode == 0 and r.stdout.startswith("accepted")
    try:
        code = demo.wait(timeout=30)
    except subprocess.TimeoutExpired:
        demo.kill()
        code = None
    stop.set()
    for s in held:
        s.close()
    for th in threads:
        th.join(timeout=5)
    err.close()
    text = open(os.path.join(out, f"demo-{i}.err")).read()
    ended = code == 1 and "safe-stop requested by the operator" in text
    why = "" if answered and ended else f"answered {answered} ({r.stderr.strip()!r}), exit {code}"
    return (ms if answered else None), hwm, why, quiet_ms


def main():
    quartet, out, rounds = sys.argv[1], sys.argv[2], int(sys.argv[3])
    os.makedirs(out, exist_ok=True)
    times, hwms, quiet, bad = [], [], [], 0
    for i in range(rounds):
        ms, hwm, why, quiet_ms = round_(quartet, out, i)
        if quiet_ms is not None:
            quiet.append(quiet_ms)
        if ms is not None:
            times.append(ms)
        if hwm is not None:
            hwms.append(hwm)
        ok = ms is not None and ms <= BOUND_MS and not why
        bad += not ok
        print(f"round {i + 1:3}: safe-stop {'%.1f ms' % ms if ms is not None else 'unanswered'}"
              f"  (ctl status before the crowd {quiet_ms or 0:.1f} ms)"
              f"  peak RSS {hwm / 1024 if hwm else 0:.1f} MiB  {why}", flush=True)
    within = sum(t <= BOUND_MS for t in times)
    print(f"safe-stop answered within {BOUND_MS:.0f} ms: {within} of {rounds}; "
          f"answer p50 {statistics.median(times):.1f} ms, max {max(times):.1f} ms "
          f"(ctl status without the crowd p50 {statistics.median(quiet):.1f} ms); "
          f"daemon peak RSS under load max {max(hwms) / 1024:.1f} MiB "
          f"({CROWD} idle + {CROWD} slowloris + {CROWD} garbage socket clients, {CROWD} live)")
    sys.exit(0 if bad == 0 else 1)


if __name__ == "__main__":
    main()
