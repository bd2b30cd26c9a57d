"""Replace sections of a benchmark file by freshly measured ones (same ``## `` titles).

``make bench`` rewrites results/bench.md whole; this keeps the other sections when only
some benchmarks are rerun:

    python benchmarks/replay_speed.py --out new.md
    python benchmarks/replace_section.py results/bench.md new.md
"""

from __future__ import annotations

import re
import sys
from pathlib import Path


def sections(text: str) -> list[tuple[str, str]]:
    """(title, text) of every ``## `` section; the preamble has title ''."""
    parts = re.split(r"(?m)^(?=## )", text)
    return [(p.splitlines()[0] if p.startswith("## ") else "", p) for p in parts]


def main() -> None:
    target, fresh = Path(sys.argv[1]), Path(sys.argv[2])
    new = dict(sections(fresh.read_text(encoding="utf-8")))
    out, seen = [], set()
    for title, body in sections(target.read_text(encoding="utf-8")):
        out.append(new.get(title, body) if title else body)
        seen.add(title)
    out += [body for title, body in new.items() if title and title not in seen]
    target.write_text("".join(out), encoding="utf-8")


if __name__ == "__main__":
    main()
