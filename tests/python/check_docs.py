#!/usr/bin/env python3
"""The README and docs/ as a reader meets them, checked against the program and the repository.

- Every fenced block whose info string is `sh runnable` runs (bash -euo pipefail), in the
  order of its page, in a scratch folder of that page (so a later block reads what an earlier
  one wrote) where `docs/`, `deploy/`, `model/` and `dbc/` are the repository's; the
  binaries under test come first on PATH; each block within BLOCK_TIMEOUT_S.
- A block preceded by `<!-- output of: COMMAND -->` is what COMMAND prints: COMMAND runs
  and every line of the block must be a line of its output (stdout and stderr).
- Every relative link resolves to a file of the repository, and an anchor to a heading of it.
- README.md has at most README_MAX_LINES lines.
- deployment.md's install steps are deploy/quartet.service's head, line for line, and the
  minimum Rust the pages name is Cargo.toml's rust-version.

Usage: check_docs.py BIN_DIR          (BIN_DIR holds quartet, quartet-plantsim, quartet-fleet)
Ends with 'docs check: N passed, M failed'.
"""
import os
import re
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
README_MAX_LINES = 200
BLOCK_TIMEOUT_S = 180
LINKED_IN = ["docs", "deploy", "model", "dbc", "plantsim"]

passed = 0
failed = 0


def check(ok, what):
    global passed, failed
    if ok:
        passed += 1
    else:
        failed += 1
        print(f"FAIL: {what}")


def pages():
    return [ROOT / "README.md"] + sorted((ROOT / "docs").glob("*.md"))


FENCE = re.compile(r"^```(.*)$")


def blocks(text):
    """[(line number, info string, body, the comment line before it or None)]"""
    out, lines, i = [], text.split("\n"), 0
    while i < len(lines):
        m = FENCE.match(lines[i])
        if m and m.group(1).strip():
            start, info = i, m.group(1).strip()
            j = i + 1
            while j < len(lines) and lines[j] != "```":
                j += 1
            before = lines[start - 1].strip() if start > 0 else ""
            out.append((start + 1, info, "\n".join(lines[start + 1 : j]), before))
            i = j + 1
        else:
            i += 1
    return out


def slug(heading):
    """GitHub's anchor of a heading."""
    s = heading.strip().lower()
    s = re.sub(r"[^\w\- ]", "", s)
    return s.replace(" ", "-")


def anchors(path):
    text = path.read_text()
    text = re.sub(r"```.*?```", "", text, flags=re.S)
    return {slug(m.group(1)) for m in re.finditer(r"^#+ (.*)$", text, flags=re.M)}


def check_links(page):
    text = re.sub(r"```.*?```", "", page.read_text(), flags=re.S)
    for m in re.finditer(r"\]\(([^)\s]+)\)", text):
        url = m.group(1)
        if re.match(r"[a-z]+:", url):
            continue
        target, _, anchor = url.partition("#")
        dest = (page.parent / target).resolve() if target else page
        rel = page.relative_to(ROOT)
        if not dest.exists():
            check(False, f"{rel}: link {url}: no such file")
            continue
        if anchor and dest.suffix == ".md":
            check(anchor in anchors(dest), f"{rel}: link {url}: no heading #{anchor} in {dest.name}")
        else:
            check(True, "")


def run(cmd, cwd, env):
    try:
        p = subprocess.run(["bash", "-euo", "pipefail", "-c", cmd], cwd=cwd, env=env,
                           capture_output=True, text=True, timeout=BLOCK_TIMEOUT_S)
        return p.returncode, p.stdout + p.stderr
    except subprocess.TimeoutExpired as e:
        out = (e.stdout or b"").decode(errors="replace") + (e.stderr or b"").decode(errors="replace")
        return f"timed out after {BLOCK_TIMEOUT_S} s", out


def check_runnable(page, bin_dir):
    rel = page.relative_to(ROOT)
    found = blocks(page.read_text())
    todo = [b for b in found if b[1] == "sh runnable" or b[3].startswith("<!-- output of:")]
    if not todo:
        return 0
    scratch = Path(tempfile.mkdtemp(prefix="quartet-docs-"))
    for d in LINKED_IN:
        os.symlink(ROOT / d, scratch / d)
    env = dict(os.environ, PATH=f"{bin_dir}:{os.environ['PATH']}")
    n = 0
    try:
        for line, info, body, before in todo:
            if info == "sh runnable":
                rc, out = run(body, scratch, env)
                n += 1
                check(rc == 0, f"{rel}:{line}: the runnable block exited {rc}:\n{out[-3000:]}")
            else:
                cmd = before[len("<!-- output of:"):].rstrip("->").strip()
                rc, out = run(cmd, scratch, env)
                n += 1
                check(rc == 0, f"{rel}:{line}: `{cmd}` exited {rc}:\n{out[-3000:]}")
                have = {l.rstrip() for l in out.split("\n")}
                for want in body.split("\n"):
                    check(want.rstrip() in have,
                          f"{rel}:{line}: `{cmd}` no longer prints the line\n  {want}")
    finally:
        shutil.rmtree(scratch, ignore_errors=True)
    return n


def check_install_steps():
    unit = (ROOT / "deploy/quartet.service").read_text().split("\n")
    steps, on = [], False
    for l in unit:
        if l.startswith("# Install:"):
            on = True
            l = "#" + l[len("# Install:"):]
        if on:
            if not l.startswith("#  ") and not l.startswith("# "):
                break
            s = l[1:].strip()
            if s.startswith("Then:"):
                break
            steps.append(re.sub(r"\s+\(.*\)$", "", s).strip())
    doc = (ROOT / "docs/deployment.md").read_text()
    want = [b for b in blocks(doc) if b[3].startswith("<!-- install steps")]
    check(len(want) == 1, "docs/deployment.md: one block of install steps")
    if want:
        lines = [l.strip() for l in want[0][2].split("\n") if l.strip()]
        check(lines == steps, f"docs/deployment.md's install steps are deploy/quartet.service's head:\n"
              f"  doc:  {lines}\n  unit: {steps}")


def check_rust_version():
    m = re.search(r'^rust-version = "([0-9.]+)"', (ROOT / "Cargo.toml").read_text(), flags=re.M)
    check(m is not None, "Cargo.toml has a rust-version")
    for page in pages():
        for v in re.findall(r"Rust ([0-9]+\.[0-9]+) or newer", page.read_text()):
            check(m and v == m.group(1),
                  f"{page.relative_to(ROOT)}: names Rust {v}, Cargo.toml's rust-version is {m and m.group(1)}")


def main():
    if len(sys.argv) != 2:
        print(__doc__.strip().split("\n\n")[-1])
        sys.exit(2)
    bin_dir = Path(sys.argv[1]).resolve()
    for b in ["quartet", "quartet-plantsim", "quartet-fleet"]:
        if not (bin_dir / b).is_file():
            print(f"error: {bin_dir / b}: not built")
            sys.exit(2)
    n_lines = len((ROOT / "README.md").read_text().rstrip("\n").split("\n"))
    check(n_lines <= README_MAX_LINES, f"README.md has {n_lines} lines, at most {README_MAX_LINES}")
    ran = 0
    for page in pages():
        check_links(page)
        ran += check_runnable(page, bin_dir)
    check_install_steps()
    check_rust_version()
    print(f"docs check: {len(pages())} pages, {ran} runnable blocks; {passed} passed, {failed} failed")
    sys.exit(1 if failed else 0)


if __name__ == "__main__":
    main()
