"""Gap awareness of PER-HRL's state: a logistic probe on the encoder output for "a
target-lane vehicle within 5 m" (rampbench.probe), held-out AUC.

    python benchmarks/gap_probe.py [--policy RUN/policy.pt] [--episodes 40] [--out FILE.md]

Without ``--policy`` the encoder is freshly initialised (what the features carry before
any learning); with it, the trained encoder of a run. The raw inputs (the flat feature
vector of the last decision) are probed alongside, as the ceiling a linear read-out of
the features reaches.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _common import emit  # noqa: E402

from rampbench.features.observation import featurize  # noqa: E402
from rampbench.probe import collect, per_hrl_encoder, probe_auc  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--policy", default=None)
    ap.add_argument("--episodes", type=int, default=40, help="per scenario")
    ap.add_argument("--out", default=None)
    args = ap.parse_args()
    encode, reset = per_hrl_encoder(args.policy)
    rows = []
    for name, enc, rst in (
        ("PER-HRL encoder output" + (f" ({args.policy})" if args.policy else " (fresh)"),
         encode, reset),
        ("PER-HRL input features (last decision)", featurize, lambda: None),
    ):  # fmt: skip
        codes, labels, groups = collect(enc, rst, episodes=args.episodes)
        r = probe_auc(codes, labels, groups)
        rows.append(f"| {name} | {r['auc']:.3f} | {r['train_auc']:.3f} | {r['l2']:g} | "
                    f"{int(r['states'])} | {int(r['positives'])} |")  # fmt: skip
    emit(
        [
            "## Gap awareness: a linear probe of PER-HRL's state",
            "",
            f"`python benchmarks/gap_probe.py{' --policy ' + args.policy if args.policy else ''}"
            f" --episodes {args.episodes}`: random-reference episodes (seeds from 90 000) on "
            "both scenarios, the decisions where a lane change is feasible; label: a "
            "target-lane vehicle within 5 m bumper to bumper (ground truth); L2 logistic "
            "regression, its L2 weight chosen by 3-fold cross-validation on the training "
            "episodes, 30 % of the episodes held out.",
            "",
            "| state | held-out AUC | train AUC | L2 | states | positives |",
            "|---|---|---|---|---|---|",
            *rows,
        ],
        args.out,
    )


if __name__ == "__main__":
    main()
