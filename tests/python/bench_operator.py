#!/usr/bin/env python3
"""The operation benchmark of issue 15: the loop's lateness and compute with the operator's
side under load against the same run without it, in one invocation, lockstep and wall clock.

Each run is `quartet demo --duration S --trajectory square.toml --socket S --live
127.0.0.1:PORT --record R` (a square traced for the whole run). Quiet: nobody connects.
Loaded, for the whole run:
  - a live client subscribed to every channel, reading everything (its /control/state rate
    in Hz on the wall clock is reported),
  - a stalled client: connects, subscribes to every channel, never reads,
  - 20 clients connecting, subscribing to /control/state, reading 0.2-1 s and leaving, over
    and over,
  - 1000 requests on the operator socket (`status`, one in ten malformed or unknown, which
    must be refused), spread over the run, over 10 connections.
The quiet run brackets the loaded one (before and after: a VM's timing drifts over
minutes); the loop's percentiles (from `quartet analyze` of each recording) are compared
with the mean of the two. In lockstep, which is deterministic, the commands on the bus of
every run must be identical to the first quiet run's. The daemon's resident memory is
sampled every 0.5 s. The clients run in a process of their own at nice 19.

Usage: bench_operator.py QUARTET_BINARY OUT_DIR SECONDS
Prints the tables; exit 1 when a run failed (not when a ratio is beyond 1.1: a benchmark)."""
import json
import os
import random
import socket
import subprocess
import sys
import threading
import time

from websockets.sync.client import connect

CHURNERS = 20
REQUESTS = 1000
SQUARE = [(230, 230, 90), (270, 230, 95), (270, 270, 90), (230, 270, 85)]


def square_toml(seconds):
    """A square traced corner to corner, a corner every 1.5 s, for the whole run."""
    lines = ["# the operation benchmark's motion: a square, corner to corner every 1.5 s"]
    t, i = 0.2, 0
    while t < seconds:
        x, y, psi = SQUARE[i % 4]
        lines += ["[[waypoint]]", f"t_s = {t:.1f}", f"x_mm = {x}", f"y_mm = {y}", f"psi_deg = {psi}"]
        t, i = t + 1.5, i + 1
    return "\n".join(lines) + "\n"


def rss_kib(pid):
    try:
        with open(f"/proc/{pid}/status") as f:
            for line in f:
                if line.startswith("VmRSS:"):
                    return int(line.split()[1])
    except OSError:
        return None
    return None


def ws_connect(port, deadline, done, max_queue=16, ping_interval=20):
    while time.monotonic() < deadline and not done.is_set():
        try:
            return connect(f"ws://127.0.0.1:{port}", subprotocols=["foxglove.sdk.v1"], open_timeout=5,
                           max_size=None, max_queue=max_queue, close_timeout=1, ping_interval=ping_interval)
        except OSError:
            time.sleep(0.05)
    raise TimeoutError(f"live view on port {port} not up" if not done.is_set() else "the run ended")


def advertised(ws, want=5):  # the recording's five topics (quartet_record::messages::Topic::RECORDED)
    chans = {}
    while len(chans) < want:
        m = json.loads(ws.recv(timeout=10))
        if m.get("op") == "advertise":
            for c in m["channels"]:
                chans[c["topic"]] = c["id"]
    return chans


def subscribe(ws, ids):
    ws.send(json.dumps({"op": "subscribe",
                        "subscriptions": [{"id": i + 1, "channelId": c} for i, c in enumerate(ids)]}))


class Load:
    """The clients of a loaded run, on threads; `stop()` ends them and returns figures."""

    def __init__(self, port, sock, lockstep, seconds):
        self.port, self.sock, self.lockstep, self.seconds = port, sock, lockstep, seconds
        self.done = threading.Event()
        self.errors = []
        self.cut_short = set()  # clients whose work the daemon's end cut short
        self.state_times = []  # wall times of /control/state at the live client
        self.sessions = 0
        self.replies = {"ok": 0, "refused": 0, "wrong": 0}
        self.reply_ms = []
        self.threads = [threading.Thread(target=self.guard(f), daemon=True)
                        for f in [self.live, self.stall, self.requests] + [self.churn] * CHURNERS]

    def guard(self, f):
        def run():
            try:
                f()
            except Exception as e:  # noqa: BLE001 (a failing client is reported, not fatal)
                # The server closes every connection as the daemon ends: a failure only
                # while the daemon still answers on its socket.
                if not self.done.is_set() and self.daemon_answers():
                    self.errors.append(f"{f.__name__}: {type(e).__name__}: {e}")
                else:
                    self.cut_short.add(f.__name__)  # the daemon ended under it
        return run

    def daemon_answers(self):
        try:
            with socket.socket(socket.AF_UNIX) as s:
                s.settimeout(1)
                s.connect(self.sock)
                s.sendall(b'{"cmd": "status"}\n')
                return json.loads(s.makefile("rb").readline()).get("ok") is True
        except (OSError, ValueError):
            return False

    def start(self):
        for t in self.threads:
            t.start()

    def live(self):
        ws = ws_connect(self.port, time.monotonic() + 30, self.done)
        chans = advertised(ws)
        subscribe(ws, list(chans.values()))
        state = list(chans.values()).index(chans["/control/state"]) + 1
        while not self.done.is_set():
            try:
                m = ws.recv(timeout=0.5)
            except TimeoutError:
                continue
            if isinstance(m, bytes) and m[0] == 1 and int.from_bytes(m[1:5], "little") == state:
                self.state_times.append(time.monotonic())
        ws.close()

    def stall(self):
        # websockets reads on a thread of its own until `max_queue` messages wait: then it
        # stops reading the socket, and the server's sends to it back up.
        # No keepalive pings: their pongs would wait unread and the library close it.
        ws = ws_connect(self.port, time.monotonic() + 30, self.done, max_queue=1, ping_interval=None)
        chans = advertised(ws)
        subscribe(ws, list(chans.values()))
        self.done.wait()  # held open, never read again, until the run ends
        ws.close()

    def churn(self):
        rng = random.Random(threading.get_ident())
        while not self.done.is_set():
            ws = ws_connect(self.port, time.monotonic() + 30, self.done)
            chans = advertised(ws)
            subscribe(ws, [chans["/control/state"]])
            end = time.monotonic() + rng.uniform(0.2, 1.0)
            while time.monotonic() < end and not self.done.is_set():
                try:
                    ws.recv(timeout=0.2)
                except TimeoutError:
                    pass
            ws.close()
            self.sessions += 1

    def requests(self):
        deadline = time.monotonic() + 30
        while not os.path.exists(self.sock) and time.monotonic() < deadline:
            time.sleep(0.05)
        # Spread over the run on the wall clock; as fast as replies come in lockstep.
        gap = 0.0 if self.lockstep else 0.8 * self.seconds / REQUESTS
        for c in range(10):
            s = socket.socket(socket.AF_UNIX)
            s.settimeout(5)
            s.connect(self.sock)
            f = s.makefile("rwb")
            for k in range(REQUESTS // 10):
                n = c * (REQUESTS // 10) + k
                if self.done.is_set():
                    self.cut_short.add("requests")
                    return
                bad = n % 10 == 9
                line = (b"{not json\n" if n % 20 == 9 else b'{"cmd": "launch"}\n') if bad else b'{"cmd": "status"}\n'
                t0 = time.monotonic()
                f.write(line)
                f.flush()
                reply = json.loads(f.readline())
                self.reply_ms.append((time.monotonic() - t0) * 1e3)
                if reply.get("ok") is (not bad):
                    self.replies["refused" if bad else "ok"] += 1
                else:
                    self.replies["wrong"] += 1
                time.sleep(gap)
            s.close()

    def stop(self):
        self.done.set()
        end = time.monotonic() + 10  # every client ends within 10 s, all together
        for t in self.threads:
            t.join(timeout=max(0.0, end - time.monotonic()))
        return {"state_times": self.state_times, "sessions": self.sessions, "replies": self.replies,
                "reply_ms": self.reply_ms, "errors": self.errors, "cut_short": sorted(self.cut_short)}


def load_main(port, sock, lockstep, seconds, out_json):
    """The clients, in a process of their own at nice 19 (so that on two CPUs they take what
    the daemon leaves, as an operator's laptop would, not the lockstep loop's CPU), until
    SIGTERM; their figures to OUT_JSON."""
    import signal
    os.nice(19)
    load = Load(int(port), sock, lockstep == "1", int(seconds))
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    load.start()
    while not stop.wait(0.2):
        pass
    with open(out_json, "w") as f:
        json.dump(load.stop(), f)


def run(quartet, out, name, lockstep, seconds, loaded, port):
    rec = os.path.join(out, f"{name}.mcap")
    sock = os.path.join(out, f"{name}.sock")
    cmd = [quartet, "demo", "--duration", str(seconds), "--trajectory", os.path.join(out, "square.toml"),
           "--socket", sock, "--live", f"127.0.0.1:{port}", "--record", rec]
    if lockstep:
        cmd.insert(2, "--lockstep")
    err = open(os.path.join(out, f"{name}.log"), "w")
    t0 = time.monotonic()
    demo = subprocess.Popen(cmd, stderr=err)
    load = None
    if loaded:
        load_json = os.path.join(out, f"{name}-load.json")
        load = subprocess.Popen([sys.executable, __file__, "load", str(port), sock, "1" if lockstep else "0",
                                 str(seconds), load_json])
    rss = []
    while demo.poll() is None:
        r = rss_kib(demo.pid)
        if r is not None:
            rss.append((time.monotonic() - t0, r))
        time.sleep(0.5)
        if time.monotonic() - t0 > 3 * seconds + 120:
            demo.kill()
            raise TimeoutError(f"{name}: the demo did not end within {3 * seconds + 120} s")
    wall = time.monotonic() - t0
    if load:
        load.terminate()
        load.wait(timeout=60)
        load = json.load(open(load_json))
    subprocess.run([quartet, "analyze", rec, "--format", "json", "--no-figures", "--out",
                    os.path.join(out, f"{name}-analysis")], check=True, capture_output=True, timeout=600)
    m = json.load(open(os.path.join(out, f"{name}-analysis", "metrics.json")))
    return {"name": name, "rc": demo.returncode, "wall_s": wall, "timing": m["timing"],
            "summary": m.get("daemon_summary") or {}, "rss": rss, "load": load}


def commands(path):
    """What the daemon sent, cycle by cycle: [(k, id, data)] of the recording's /can/tx."""
    import recording
    with open(path, "rb") as f:
        return [(m["k"], m["id"], m["data"]) for _, _, _, m in
                recording.messages(recording.reader(f), topics=["/can/tx"])]


def pcts(d):
    return [d["p50"], d["p99"], d["p999"], d["max"]]


def main():
    quartet, out, seconds = sys.argv[1], sys.argv[2], int(sys.argv[3])
    os.makedirs(out, exist_ok=True)
    with open(os.path.join(out, "square.toml"), "w") as f:
        f.write(square_toml(seconds))
    port = 20000 + os.getpid() % 20000
    failed = []
    for pacing, lockstep in [("lockstep", True), ("wall clock", False)]:
        tag = "lockstep" if lockstep else "wall"
        runs = []
        for name, loaded in [(f"{tag}-quiet-before", False), (f"{tag}-loaded", True), (f"{tag}-quiet-after", False)]:
            print(f"bench-operator: {name}: quartet demo{' --lockstep' if lockstep else ''} --duration {seconds}"
                  f"{' with the clients' if loaded else ''}", file=sys.stderr, flush=True)
            r = run(quartet, out, name, lockstep, seconds, loaded, port)
            port += 1
            runs.append(r)
            if r["rc"] != 0 or r["summary"].get("state") != "stopped":
                failed.append(f"{name}: exit {r['rc']}, {r['summary'].get('state')}: {r['summary'].get('reason')}")
        before, loaded, after = runs
        cycles = ", ".join(str(r["summary"].get("cycles", "?")) for r in runs)
        walls = ", ".join(f"{r['wall_s']:.0f}" for r in runs)
        print(f"\n{pacing}: {seconds} s in Running each (cycles: {cycles}; wall {walls} s)")
        print(f"{'µs':<30}{'p50':>9}{'p99':>9}{'p99.9':>9}{'max':>9}")
        # In lockstep, wake→send includes handing the commands to the emulated drives' thread
        # and waiting for its answers: on idle CPUs the VM wakes that thread late.
        kinds = [("compute (wake→send)" + (", the drives' answers included" if lockstep else ""), "compute_us")]
        if not lockstep:
            kinds.insert(0, ("wake-up lateness", "lateness_us"))
        for title, key in kinds:
            print(title)
            q = [(a + b) / 2 for a, b in zip(pcts(before["timing"][key]), pcts(after["timing"][key]))]
            lo = pcts(loaded["timing"][key])
            for label, v in [("quiet before", pcts(before["timing"][key])), ("quiet after", pcts(after["timing"][key])),
                             ("quiet (mean of the two)", q), ("loaded", lo)]:
                print(f"  {label:<28}" + "".join(f"{x:>9.1f}" for x in v))
            print(f"  {'ratio loaded / quiet':<28}" + "".join(f"{a / b:>9.2f}" if b > 0 else f"{'-':>9}"
                                                        for a, b in zip(lo, q)))
        for r in runs:
            rss = [k for _, k in r["rss"]]
            if rss:
                quarter = [k for t, k in r["rss"] if t >= r["wall_s"] / 4]
                print(f"  {r['name']}: resident memory max {max(rss) / 1024:.1f} MiB; from a quarter of the run "
                      f"on {min(quarter or rss) / 1024:.1f}..{max(quarter or rss) / 1024:.1f} MiB "
                      f"({len(rss)} samples); overruns {r['timing']['overruns']}")
        if lockstep:
            # Lockstep is deterministic: the clients must not change a single command.
            ref = commands(os.path.join(out, f"{before['name']}.mcap"))
            for r in (loaded, after):
                same = commands(os.path.join(out, f"{r['name']}.mcap")) == ref
                print(f"  {r['name']}: its {len(ref)} commands on the bus "
                      f"{'identical to' if same else 'DIFFERENT from'} {before['name']}'s")
                if not same:
                    failed.append(f"{r['name']}: commands differ from the quiet run's")
        ld = loaded["load"]
        st = ld["state_times"]
        span = st[-1] - st[0] if len(st) > 1 else 0
        rate = (len(st) - 1) / span if span > 0 else 0.0
        rms = sorted(ld["reply_ms"])
        p = (lambda q: rms[min(len(rms) - 1, int(q * len(rms)))]) if rms else (lambda q: float("nan"))
        print(f"  load: live client {len(st)} /control/state messages, {rate:.1f} Hz on the wall clock"
              f"{' (lockstep runs faster than 1 kHz)' if lockstep else ''}; "
              f"{ld['sessions']} client sessions of the 20 churners; {sum(ld['replies'].values())} requests: "
              f"{ld['replies']['ok']} answered, {ld['replies']['refused']} bad ones refused, {ld['replies']['wrong']} wrong; "
              f"reply p50/p99/max {p(0.5):.2f}/{p(0.99):.2f}/{rms[-1] if rms else float('nan'):.2f} ms")
        failed += sorted(set(ld["errors"]))
        made = sum(ld['replies'].values())
        # A lockstep run is over sooner than its simulated seconds: a short one can end before
        # the last request (each made only once the one before was answered). That is the
        # run's length, not a failure; on the wall clock the requests end at 80 % of the run.
        ended_first = lockstep and "requests" in ld.get("cut_short", [])
        if made < REQUESTS and ended_first and not ld['replies']["wrong"]:
            print(f"  load: the lockstep run ended when {made} of the {REQUESTS} requests had been "
                  f"answered, none wrongly (a longer --seconds makes all {REQUESTS})")
        elif ld['replies']["wrong"] or made < REQUESTS:
            failed.append(f"{pacing}: {made} of {REQUESTS} requests answered, "
                          f"{ld['replies']['wrong']} wrongly")
    for f in failed:
        print(f"bench-operator: FAILED: {f}")
    sys.exit(1 if failed else 0)


if __name__ == "__main__":
    if sys.argv[1] == "load":
        load_main(*sys.argv[2:7])
    else:
        main()
