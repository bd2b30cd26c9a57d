"""results/ stays lean: only what the current code produced and a reader needs."""

from pathlib import Path

BUDGET_MB = 60.0


def test_results_stay_within_the_size_budget():
    root = Path(__file__).resolve().parent.parent / "results"
    size = sum(p.stat().st_size for p in root.rglob("*") if p.is_file())
    # resume state is git-ignored and never counts (a local run may hold it)
    ignored = sum(
        p.stat().st_size for p in root.rglob("*") if p.name in ("checkpoint.pt", "last_policy.pt")
    )
    assert (size - ignored) / 1e6 <= BUDGET_MB, f"results/ holds {(size - ignored) / 1e6:.1f} MB"
