"""A linear probe of what a state encoding knows: can a logistic regression on it tell
whether the lane change would start into a gap under 5 m?

States come from episodes of the random reference (seeds from ``PROBE_SEED_START``,
apart from training, validation, evaluation and diagnostic seeds) at the decisions where
a lane change is feasible. The label is the ground truth, not the sensed view: a vehicle
in the target lane whose bumper is within 5 m of the ego's, ahead or behind (overlap
included). Split by episode (no state of a test episode is trained on); score: the
held-out ROC AUC.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import torch

PROBE_SEED_START = 90_000
GAP_M = 5.0


def target_gap_label(env) -> float | None:
    """1 if a vehicle in the target lane has its bumper within ``GAP_M`` of the ego's,
    ahead or behind (overlap included), 0 if none has, None where no lane change is
    possible. Only vehicles *in* that lane count (highway-env's neighbour search would
    also return own-lane vehicles upstream of a lane that begins beside the ego)."""
    target = env.lane_change_target()
    if target is None:
        return None
    ego, lane_ids = env.vehicle, env.layout.lane_ids
    target_id = lane_ids[target]
    for other in env.road.vehicles:
        if other is ego or lane_ids.get(other.lane_index) != target_id:
            continue
        gap = abs(float(other.position[0] - ego.position[0])) - (ego.LENGTH + other.LENGTH) / 2
        if gap < GAP_M:
            return 1.0
    return 0.0


def collect(
    encode: Callable[[dict], np.ndarray],
    reset: Callable[[], None],
    scenarios: tuple[str, ...] = ("cut-in", "cut-out"),
    episodes: int = 40,
    seed: int = PROBE_SEED_START,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(codes (n, d), labels (n,), episode of each state (n,)). ``encode(obs)`` is called
    at every decision (so a recurrent encoder keeps its history); ``reset()`` at each
    episode start."""
    from rampbench.agents.reference import RandomMethod
    from rampbench.scenarios import make

    codes, labels, groups = [], [], []
    k = 0
    for scenario in scenarios:
        env = make(scenario, {"record_trace": False})
        policy = RandomMethod(env.observation_space, env.action_space, seed=seed)
        for _ in range(episodes):
            obs, _ = env.reset(seed=seed + k)
            reset()
            done = False
            while not done:
                code = encode(obs)
                label = target_gap_label(env)
                if label is not None:
                    codes.append(code)
                    labels.append(label)
                    groups.append(k)
                obs, _, terminated, truncated, _ = env.step(policy.act(obs))
                done = terminated or truncated
            k += 1
    return np.asarray(codes, np.float32), np.asarray(labels), np.asarray(groups)


def roc_auc(scores: np.ndarray, labels: np.ndarray) -> float:
    """Area under the ROC curve (the Mann-Whitney statistic, ties counted half)."""
    from scipy.stats import rankdata

    pos, neg = labels > 0.5, labels < 0.5
    if not pos.any() or not neg.any():
        return float("nan")
    ranks = rankdata(scores)
    return float((ranks[pos].sum() - pos.sum() * (pos.sum() + 1) / 2) / (pos.sum() * neg.sum()))


def _fit(x: torch.Tensor, y: torch.Tensor, l2: float) -> torch.nn.Linear:
    torch.manual_seed(0)
    linear = torch.nn.Linear(x.shape[1], 1)
    opt = torch.optim.LBFGS(linear.parameters(), max_iter=200, line_search_fn="strong_wolfe")

    def closure():
        opt.zero_grad()
        loss = torch.nn.functional.binary_cross_entropy_with_logits(linear(x)[:, 0], y)
        loss = loss + l2 * linear.weight.pow(2).sum()
        loss.backward()
        return loss

    opt.step(closure)
    return linear


L2_GRID = (1e-4, 1e-3, 1e-2, 1e-1)


def probe_auc(
    codes: np.ndarray, labels: np.ndarray, groups: np.ndarray, test_share: float = 0.3
) -> dict[str, float]:
    """Fit an L2 logistic regression on the episodes of the first (1 - test_share) and
    score the rest: ``{"auc", "train_auc", "l2", "states", "positives"}``. The L2 weight
    is chosen from ``L2_GRID`` by 3-fold cross-validation over the training episodes
    (the held-out episodes never choose anything)."""
    episodes = np.unique(groups)
    cut = np.quantile(episodes, 1.0 - test_share)
    train, test = groups <= cut, groups > cut
    mean, std = codes[train].mean(0), codes[train].std(0) + 1e-6
    x = torch.from_numpy((codes - mean) / std)
    y = torch.from_numpy(labels.astype(np.float32))
    folds = np.array_split(episodes[episodes <= cut], 3)
    best, best_auc = L2_GRID[0], -1.0
    for l2 in L2_GRID:
        aucs = []
        for fold in folds:
            val = np.isin(groups, fold)
            fit = train & ~val
            linear = _fit(x[torch.from_numpy(fit)], y[torch.from_numpy(fit)], l2)
            with torch.no_grad():
                scores = linear(x[torch.from_numpy(val)])[:, 0].numpy()
            aucs.append(roc_auc(scores, labels[val]))
        score = float(np.nanmean(aucs))
        if score > best_auc:
            best, best_auc = l2, score
    linear = _fit(x[torch.from_numpy(train)], y[torch.from_numpy(train)], best)
    with torch.no_grad():
        scores = linear(x)[:, 0].numpy()
    return {
        "auc": roc_auc(scores[test], labels[test]),
        "train_auc": roc_auc(scores[train], labels[train]),
        "l2": best,
        "states": float(len(labels)),
        "positives": float(labels.sum()),
    }


def per_hrl_encoder(policy: str | None = None, seed: int = 0):
    """(encode, reset) of PER-HRL's encoder: fresh weights, or those of a ``policy.pt``."""
    from rampbench.agents.per_hrl import PERHRL
    from rampbench.scenarios import make

    env = make("cut-in", {"record_trace": False})
    agent = PERHRL(env.observation_space, env.action_space, seed=seed)
    if policy:
        blob = torch.load(policy, map_location="cpu", weights_only=False)
        agent = PERHRL(env.observation_space, env.action_space, blob.get("config"), seed=seed)
        agent.load(policy)

    def encode(obs: dict) -> np.ndarray:
        agent.act(obs, deterministic=True)
        assert agent._last_seq is not None
        with torch.no_grad():
            return agent.net.encoder(torch.from_numpy(agent._last_seq)[None])[0].numpy()

    return encode, agent.reset
