"""Put freshly measured sections into a benchmark file (same ``## `` titles replaced,
new ones appended), each stamped with where and when it was measured; every other
section and the hand-written preamble stay as they are.

``make bench`` measures into a fresh file and merges it with this, so that a rerun of
some benchmarks never erases the notes or the sections it did not measure:

    python benchmarks/replay_speed.py --out new.md
    python benchmarks/replace_section.py results/bench.md new.md
"""

from __future__ import annotations

import os
import platform
import re
import subprocess
import sys
import time
from pathlib import Path

STAMP = "_Measured at "


def sections(text: str) -> list[tuple[str, str]]:
    """(title, text) of every ``## `` section; the preamble has title ''."""
    parts = re.split(r"(?m)^(?=## )", text)
    return [(p.splitlines()[0] if p.startswith("## ") else "", p) for p in parts]


def machine() -> str:
    """The CPU model and core count, as the kernel names them."""
    model = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                model = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return f"{model}, {os.cpu_count()} cores"


def stamp(root: Path) -> str:
    """Which code, when and on what a section was measured."""
    try:
        done = subprocess.run(["git", "rev-parse", "--short=7", "HEAD"], cwd=root,
                              capture_output=True, text=True, check=True)  # fmt: skip
        commit = done.stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        commit = "unknown"
    day = time.strftime("%Y-%m-%d", time.gmtime())
    return f"{STAMP}commit {commit} on {day}, {machine()}._\n"


def stamped(body: str, line: str) -> str:
    """``body`` with ``line`` right under its title (an older stamp replaced)."""
    title, _, rest = body.partition("\n")
    rest = re.sub(rf"^\n?{re.escape(STAMP)}.*\n", "", rest, count=1)
    return f"{title}\n\n{line}{rest if rest.startswith(chr(10)) else chr(10) + rest}"


def merge(target_text: str, fresh_text: str, line: str) -> str:
    new = {t: stamped(b, line) for t, b in sections(fresh_text) if t}
    out, seen = [], set()
    for title, body in sections(target_text):
        out.append(new.get(title, body) if title else body)
        seen.add(title)
    out += [body for title, body in new.items() if title not in seen]
    return "".join(out)


def main() -> None:
    target, fresh = Path(sys.argv[1]), Path(sys.argv[2])
    old = target.read_text(encoding="utf-8") if target.exists() else "# Benchmarks\n\n"
    line = stamp(target.resolve().parent)
    target.write_text(merge(old, fresh.read_text(encoding="utf-8"), line), encoding="utf-8")


if __name__ == "__main__":
    main()
