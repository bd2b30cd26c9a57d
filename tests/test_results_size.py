"""results/ stays lean: only what the current code produced and a reader needs."""

from pathlib import Path

# The paper grid at its 3 seeds: 42 run folders of 1.2-4 MB (a Robust-HRL policy alone is
# 2.9 MB), about 85 MB, the reference evaluations (5 MB) and the report's figures and
# videos (3 MB). Raised from 60 MB when the second seeds had filled that; what else
# lands in results/ has to fit beside the grid.
BUDGET_MB = 100.0


def test_results_stay_within_the_size_budget():
    root = Path(__file__).resolve().parent.parent / "results"
    size = sum(p.stat().st_size for p in root.rglob("*") if p.is_file())
    # resume state is git-ignored and never counts (a local run may hold it)
    ignored = sum(
        p.stat().st_size for p in root.rglob("*") if p.name in ("checkpoint.pt", "last_policy.pt")
    )
    assert (size - ignored) / 1e6 <= BUDGET_MB, f"results/ holds {(size - ignored) / 1e6:.1f} MB"
