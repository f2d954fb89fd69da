"""Reading `candump -L` logs: '(seconds) iface ID#DATA' per line."""
from pathlib import Path


def entries(path):
    """[(time s, 'ID#DATA')] of every frame line, in order."""
    out = []
    for line in Path(path).read_text().splitlines():
        parts = line.split()
        if len(parts) == 3:
            out.append((float(parts[0].strip("()")), parts[2]))
    return out


def frames(path):
    """[(time s, id, payload bytes)] of every frame line, in order."""
    out = []
    for t, text in entries(path):
        fid, data = text.split("#")
        out.append((t, int(fid, 16), bytes.fromhex(data)))
    return out
