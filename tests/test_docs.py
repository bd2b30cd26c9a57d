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


def test_the_repository_cites_no_file_outside_it():
    """Design notes outside the repository are not cited: what the code needs of them is
    in docs/ (docs/design.md, docs/methods.md)."""
    outside = re.compile(r"DESIGN\.md|\bbaselines\.md|\.\./shared/")
    pages = [ROOT / "README.md", *(ROOT / "docs").glob("*.md"), *(ROOT / "results").glob("*.md")]
    sources = [*ROOT.glob("rampbench/**/*.py"), *ROOT.glob("baselines/*.py"),
               *ROOT.glob("benchmarks/*.py"), ROOT / "Makefile"]  # fmt: skip
    cited = [str(p.relative_to(ROOT)) for p in pages + sources
             if outside.search(p.read_text(encoding="utf-8"))]  # fmt: skip
    assert not cited, cited


def test_the_docs_state_what_the_code_has():
    from rampbench.scenarios import EGO_FEATURES
    from rampbench.variants import VARIANTS

    scenarios = (ROOT / "docs" / "scenarios.md").read_text(encoding="utf-8")
    assert f"`ego` ({len(EGO_FEATURES)} features" in scenarios
    commands = (ROOT / "docs" / "commands.md").read_text(encoding="utf-8")
    listed = re.findall(r"^\| `([a-z0-9.+-]+)` \|", commands, flags=re.M)
    assert set(VARIANTS) <= set(listed), sorted(set(VARIANTS) - set(listed))


def test_the_readme_status_counts_the_committed_grid():
    """The README's "N of M runs whole" is what `rampbench status` counts in the
    committed results/paper (a count typed by hand would drift as the grid grows)."""
    from rampbench.jobs import grid_progress, reproduce_grid

    text = (ROOT / "README.md").read_text(encoding="utf-8")
    stated = re.search(r"(\d+) of (\d+) runs whole", text)
    assert stated, "the README's Status gives no 'N of M runs whole'"
    grid = ROOT / "results" / "paper"
    rows, references, reference_jobs = grid_progress(reproduce_grid("paper"), grid)
    counted = (sum(r.whole for r in rows), sum(r.seeds for r in rows))
    assert (int(stated[1]), int(stated[2])) == counted
    if "and the references" in stated.string[stated.end() : stated.end() + 200]:
        assert len(references) == reference_jobs
