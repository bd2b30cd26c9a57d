"""The same-budget learning-rate sweep: one protocol that sets every method's learning rates.

Every learning method is treated alike: each of its learning rates (every config key
``lr`` or ``*_lr``) is scaled by each factor of :data:`LR_SCALES` (the variants
``lr-x0.5``, default, ``lr-x2``), and each candidate trains on the ``tune`` profile
(300 episodes, seed 0) on both scenarios. The criterion of a run is its mean greedy
validation success over the second half of training — validation seeds, never the
evaluation seeds, and the second half so that one lucky early validation does not
decide. A candidate's score is the mean of its runs' criteria over the scenarios. The
default stays unless another scale's score is higher by more than ``MARGIN_SE`` standard
errors of the difference (binomial, over the late validation episodes): with 60 such
episodes per run, a few points are noise, and the default is the prior every method
starts from. Of the scales that clear the margin, the highest score wins. ``rampbench
tune`` runs the grid (:func:`tuning_grid`, here) and ``rampbench report`` writes
``tuning.md`` / ``tuning.json`` from the run folders (:mod:`rampbench.report.tuning`).

What the sweep decides is reported, not applied: a method whose chosen scale is not 1
keeps its defaults until a commit changes them (and says so), so that every paper run's
``config.json`` shows the rates it trained with.
"""

from __future__ import annotations

from collections.abc import Iterable

from rampbench.jobs import TrainJob, training_grid
from rampbench.variants import LR_SCALE_VARIANTS

LR_SCALES = (0.5, 1.0, 2.0)
MARGIN_SE = 2.0  # standard errors by which a scale must beat the default
TUNING_PROFILE = "tune"


def tuning_grid(
    methods: Iterable[str], scenarios: Iterable[str], profile: str = TUNING_PROFILE
) -> list[TrainJob]:
    """Every (method, learning-rate scale, scenario) run of the sweep, on the profile's
    seeds, method by method in the order given (so a sweep stopped part-way has decided
    its first methods)."""
    from rampbench.config import PROFILES

    variants = [LR_SCALE_VARIANTS[s] for s in LR_SCALES]
    scenarios, seeds = list(scenarios), PROFILES[profile].seeds
    return [job for m in methods
            for job in training_grid(scenarios, [m], variants, seeds, profile)]  # fmt: skip
