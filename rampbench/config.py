"""Typed settings of the command line and of runs, and the named profiles."""

from __future__ import annotations

from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field, field_validator, model_validator

from rampbench.scenarios import DENSITIES, SCENARIOS
from rampbench.scenarios.conditions import MIXTURE, condition_names, sets_traffic
from rampbench.scenarios.reward import REWARD_VERSIONS
from rampbench.sensing import MODES

EVAL_SEED_START = 10_000  # evaluation seeds start here; training seeds stay below
VALIDATION_SEED_START = 50_000  # policy-selection episodes: neither training nor evaluation
DIAGNOSTIC_SEED_START = 70_000  # `rampbench diagnose`: apart from all of the above


class EnvSettings(BaseModel):
    """What selects one scenario variant; recorded with every evaluation."""

    model_config = ConfigDict(extra="forbid")

    scenario: str
    # "mixture" (the benchmark's training distribution) or a named condition
    # (rampbench list conditions); None: ``density`` and ``obstacle`` as given (what
    # a density or obstacle given without a condition means, and every run before
    # traffic 3 recorded)
    condition: str | None = MIXTURE
    density: str = "medium"
    obstacle: bool = False
    sensing: str = "kalman"
    reward: str = "v3"  # eq. 7's version (rampbench.scenarios.reward)

    @field_validator("scenario", "density", "sensing", "reward")
    @classmethod
    def _known(cls, v: str, info) -> str:
        choices = {
            "scenario": SCENARIOS, "density": DENSITIES, "sensing": MODES,
            "reward": REWARD_VERSIONS,
        }[info.field_name]  # fmt: skip
        if v not in choices:
            raise ValueError(f"unknown {info.field_name} {v!r}; choose from {', '.join(choices)}")
        return v

    @model_validator(mode="before")
    @classmethod
    def _density_without_condition(cls, data: Any) -> Any:
        if isinstance(data, dict) and sets_traffic(data):
            return {**data, "condition": None}
        return data

    @field_validator("condition")
    @classmethod
    def _known_condition(cls, v: str | None) -> str | None:
        if v is not None and v not in condition_names():
            raise ValueError(f"unknown condition {v!r}; choose from {', '.join(condition_names())}")
        return v

    @classmethod
    def overridden(cls, recorded: dict, overrides: dict | None) -> EnvSettings:
        """A run's recorded settings with a condition changed: a density or obstacle given
        without a condition stands for itself (condition None), as on the command line."""
        merged = {**recorded, **(overrides or {})}
        if overrides and sets_traffic(overrides):
            merged["condition"] = None
        return cls(**merged)

    def env_config(self, action_mode: str) -> dict:
        """The environment config dict these settings stand for."""
        return {
            "condition": self.condition,
            "density": self.density,
            "obstacle": self.obstacle,
            "sensing": {"mode": self.sensing},
            "reward": {"version": self.reward},
            "action_mode": action_mode,
        }


class EvalSettings(BaseModel):
    """One greedy evaluation."""

    model_config = ConfigDict(extra="forbid")

    method: str
    env: EnvSettings
    episodes: int = Field(default=200, ge=1, le=100_000)
    seed: int = Field(default=EVAL_SEED_START, ge=0)
    traces: int = Field(default=3, ge=0)


class Profile(BaseModel):
    """A budget: how long runs train and how many episodes evaluate them."""

    model_config = ConfigDict(extra="forbid")

    name: Literal["smoke", "quick", "tune", "paper"]
    train_episodes: int
    eval_episodes: int
    seeds: tuple[int, ...]
    description: str
    validate_every: int = 0  # training episodes between greedy validations (0: none)
    validate_episodes: int = 0
    condition_episodes: int = 0  # per trained run and named condition (0: none)
    # overrides of every learning method's config in this profile's runs
    method_config: dict[str, Any] = Field(default_factory=dict)
    # PER-HRL variants trained beside the grid's configurations, on these seeds
    extra_variants: tuple[str, ...] = ()
    extra_seeds: tuple[int, ...] = ()
    # the seeds below this keep their weights in the results root (rampbench slim; the
    # others keep their sha256); None: every seed
    weights_seeds: int | None = None
    # the most the kept weights of one configuration on one scenario may take: seeds
    # past it keep their sha256 instead (seed 0 always keeps its weights); None: no limit
    weights_budget_mb: float | None = None
    # seeds of one configuration trained together in one process (--seed-batch's default)
    seed_batch: int = 10
    # a method's own default where it differs from ``seed_batch``
    method_seed_batch: dict[str, int] = Field(default_factory=dict)

    def seed_batch_of(self, method: str) -> int:
        """How many seeds of ``method``'s configurations this profile trains together."""
        return self.method_seed_batch.get(method, self.seed_batch)

    def seed_batch_sizes(self, override: int | None = None) -> tuple[int, dict[str, int]]:
        """(the batch size, the methods' own sizes) a grid trains in: ``override``
        (--seed-batch) for every method, or this profile's, per method."""
        if override is not None:
            return override, {}
        return self.seed_batch, dict(self.method_seed_batch)


PROFILES = {
    "smoke": Profile(
        name="smoke", train_episodes=3, eval_episodes=3, seeds=(0,),
        description="seconds; for tests",
    ),
    "quick": Profile(
        name="quick", train_episodes=20, eval_episodes=15, seeds=(0, 1, 2),
        validate_every=10, validate_episodes=3, condition_episodes=3,
        # learning from the 64th transition (a batch) instead of the 500th, so that every
        # run of the grid, cut-out's short early episodes included, runs its updates
        method_config={"learning_starts": 64},
        description="the whole grid end to end in about 30 minutes on 2 cores; "
        "too short to learn: a pipeline check, not a result",
    ),
    "tune": Profile(
        name="tune", train_episodes=300, eval_episodes=20, seeds=(0,),
        validate_every=50, validate_episodes=20,
        description="the same-budget learning-rate sweep (rampbench tune): 300 episodes, "
        "seed 0; chosen on validation, not evaluation, seeds",
    ),
    "paper": Profile(
        name="paper", train_episodes=1500, eval_episodes=200, seeds=tuple(range(10)),
        # 50 validation episodes: at 20, one episode moved the score by 5 points and the
        # pilot's best validations tied at 95 % (docs/results.md, "The grid")
        validate_every=100, validate_episodes=50, condition_episodes=200,
        extra_variants=("no-v2v", "no-kalman", "no-per"), extra_seeds=tuple(range(5)),
        # seeds 0-2 keep their weights (the grid issue's three full run folders per
        # configuration); any other seed's digest is checked by retraining it
        # (rampbench verify, which --restore-weights can write back)
        weights_seeds=3,
        # seeds 0-2 of a configuration take at most 2.6 MB on a scenario, except
        # Robust-HRL's (2.9 MB a seed: two 256-wide LSTMs), which would take results/
        # past its 80 MB on disk (du counts each small file at 4 KiB): it keeps seed 0's
        weights_budget_mb=3.0,
        # five, not ten: a batch of ten PER-HRL seeds trains about 2.7 h on a core, longer
        # than a working session; an interrupted batch loses at most its episodes since
        # the last checkpoint, or all of them where the machine does not keep its working
        # tree. Robust-HRL one at a time: batching saves it nothing (0.96x learning cost
        # per seed), and one seed is a 20-minute job (its first grid runs: 18-22 min)
        # that fits the end of a session, where a batch of five (about 1.8 h) is lost
        seed_batch=5, method_seed_batch={"robust-hrl": 1},
        description="the paper's budget, the grid that decides: 1 500 training episodes "
        "per run, 10 seeds (no-v2v, no-kalman, no-per: 5), 200 episodes per condition",
    ),
}  # fmt: skip
