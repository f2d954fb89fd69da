#!/usr/bin/env python3
"""The recording of a daemon killed with SIGKILL, read by others' tools: the Python mcap
package's NonSeekingReader reads it linearly up to the damage, and `pymcap-cli recover`
writes a repaired copy that the seeking reader opens with a summary. Both must see the
same control cycles.

Usage: check_killed_mcap.py KILLED.mcap RECOVERED.mcap
Prints one line: what each reader saw."""
import subprocess
import sys
from pathlib import Path

from mcap.reader import NonSeekingReader

import recording


def cycles(reader):
    ks, n, last = set(), 0, None
    try:
        for _, channel, message, d in recording.messages(reader, log_time_order=False):
            if message is not last:
                n, last = n + 1, message
            if channel.topic == "/control/state":
                ks.add(d["k"])
    except Exception as e:  # the truncated tail
        return ks, n, type(e).__name__
    return ks, n, None


def main():
    killed, recovered = sys.argv[1], sys.argv[2]
    with open(killed, "rb") as f:
        ks, n, err = cycles(NonSeekingReader(f))
    assert ks, "the linear reader recovers cycles"
    cli = Path(sys.executable).parent / "pymcap-cli"
    r = subprocess.run([str(cli), "recover", killed, recovered], capture_output=True, text=True, timeout=120)
    assert r.returncode in (0, 3), r.stderr + r.stdout  # 3: input truncated, output written
    with open(recovered, "rb") as f:
        reader = recording.reader(f)
        summary = reader.get_summary()
        ks2, n2, err2 = cycles(reader)
    assert summary is not None and err2 is None, "the recovered file has a summary and reads cleanly"
    assert ks2 == ks, f"recover kept {len(ks2)} cycles, the linear reader saw {len(ks)}"
    print(f"NonSeekingReader: {n} messages, cycles {min(ks)}..{max(ks)} (stopped at {err or 'the end'}); "
          f"pymcap-cli recover: {n2} messages, same cycles, with a summary")


if __name__ == "__main__":
    main()
