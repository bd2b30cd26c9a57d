"""The README is a tour and docs/ the reference: every page is linked from the README,
and every relative link in them leads to a file of the repository."""

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
LINK = re.compile(r"\]\(([^)#\s]+)(?:#[^)]*)?\)")


def _links(page: Path) -> list[Path]:
    text = page.read_text(encoding="utf-8")
    return [
        (page.parent / target).resolve()
        for target in LINK.findall(text)
        if not re.match(r"[a-z]+://", target)
    ]


def test_every_docs_page_is_linked_from_the_readme():
    linked = set(_links(ROOT / "README.md"))
    pages = set((ROOT / "docs").glob("*.md"))
    assert pages, "no docs pages"
    assert {p.resolve() for p in pages} <= linked, sorted(p.name for p in pages - linked)


def test_relative_links_lead_to_files():
    for page in [ROOT / "README.md", ROOT / "results" / "README.md", *(ROOT / "docs").glob("*.md")]:
        missing = [str(t.relative_to(ROOT)) for t in _links(page) if not t.exists()]
        assert not missing, f"{page.relative_to(ROOT)}: {missing}"


def test_the_readme_stays_a_tour():
    """The first screen: the two commands, then what the toolkit is and the headline."""
    text = (ROOT / "README.md").read_text(encoding="utf-8")
    assert len(text.splitlines()) <= 160
    assert text.index("make reproduce") < text.index("## Headline") < text.index("## First steps")
