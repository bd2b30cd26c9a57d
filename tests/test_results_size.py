"""results/ stays lean: only what the current code produced and a reader needs."""

from pathlib import Path

# The traffic-2 grid at its 3 seeds was 54 MB: 42 run folders (policies 33 MB, a
# Robust-HRL one alone 2.7 MB; training rows 13 MB), the reference evaluations, the
# report's figures and videos. The traffic-4 pilot (9 runs, 260 reference evaluations, 81
# condition evaluations) is 22 MB, most of it rows. Evaluations keep only the traces the
# report draws (runs.kept_traces); 80 MB is the grid issue's limit for results/.
BUDGET_MB = 80.0


def test_results_stay_within_the_size_budget():
    root = Path(__file__).resolve().parent.parent / "results"
    size = sum(p.stat().st_size for p in root.rglob("*") if p.is_file())
    # resume state is git-ignored and never counts (a local run may hold it)
    ignored = sum(
        p.stat().st_size for p in root.rglob("*") if p.name in ("checkpoint.pt", "last_policy.pt")
    )
    assert (size - ignored) / 1e6 <= BUDGET_MB, f"results/ holds {(size - ignored) / 1e6:.1f} MB"


def test_results_stay_within_the_size_budget_on_disk():
    """What a clone's ``du -sh results`` reads: the files git tracks there and their
    folders, each in the blocks it takes (a small file or a folder takes 4 KiB on most
    file systems, which the byte count above does not see)."""
    import subprocess

    repo = Path(__file__).resolve().parent.parent
    listed = subprocess.run(["git", "ls-files", "-z", "results"], cwd=repo, check=True,
                            capture_output=True).stdout.decode()  # fmt: skip
    files = [Path(p) for p in listed.split("\0") if p]
    folders = {d for f in files for d in f.parents if d != Path(".")}
    on_disk = sum((repo / p).stat().st_blocks * 512 for p in [*files, *folders])
    assert on_disk / 2**20 <= BUDGET_MB, f"results/ takes {on_disk / 2**20:.1f} MiB on disk"
