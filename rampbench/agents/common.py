"""Pieces every learning method shares: small networks, target updates, what the
observation says about the lanes around the ego, and the episode bookkeeping of
exploration schedules."""

from __future__ import annotations

import io
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path

import numpy as np
import torch
from torch import nn

from rampbench.agents.base import EGO
from rampbench.files import write_bytes

VEHICLE_LENGTH = 5.0
# The most a method's own reward shaping (terms it adds to eq. 7) may sum to over one
# episode: a third of the collision penalty, so that no shaping outweighs an outcome.
SHAPING_PER_EPISODE = 0.5
FAR = 400.0
# Every learned level explores on one schedule: ε falls linearly from 1 to 0.05 over the
# first 40 % of training, and a share ε of its choices is random. Discrete levels act
# ε-greedily; continuous ones take a uniform random action, held for a few choices
# (:class:`ContinuousExploration`), else the actor's action plus Gaussian noise.
# Robust-HRL keeps its paper's reward-adaptive ε.
EXPLORATION = {"eps_start": 1.0, "eps_end": 0.05, "eps_fraction": 0.4}
# How long a continuous level's random action may be held (ours). A discrete lane-change
# choice starts a manoeuvre that lasts seconds; a speed or acceleration drawn afresh
# every choice averages out within a second or two, so without holding it a slow
# deterministic actor never sees what driving faster for a while leads to.
EXPLORE_HOLD_S = 4.0
DECISION_S = 0.5  # the scenarios' decision period (their 2 Hz policy frequency)


def mlp(
    sizes: list[int], activation: type[nn.Module] = nn.ReLU, out_activation=None
) -> nn.Sequential:
    """Linear layers with ``activation`` between them (and ``out_activation`` at the end)."""
    layers: list[nn.Module] = []
    for i in range(len(sizes) - 1):
        layers.append(nn.Linear(sizes[i], sizes[i + 1]))
        if i < len(sizes) - 2:
            layers.append(activation())
        elif out_activation is not None:
            layers.append(out_activation())
    return nn.Sequential(*layers)


def linear_epsilon(config: dict, episode: int, total: int) -> float:
    """ε before training episode ``episode`` of ``total`` (keys of :data:`EXPLORATION`)."""
    frac = min(1.0, episode / max(1.0, config["eps_fraction"] * total))
    return config["eps_start"] + frac * (config["eps_end"] - config["eps_start"])


class ContinuousExploration:
    """Training actions in [-1, 1] for a continuous level: temporally extended ε-greedy
    (εz-greedy, Dabney, Ostrovski & Barreto, ICLR 2021) around Gaussian action noise.

    When no random action is being held, one starts with probability ``p``: a uniform
    action held for ``n ~ U{1, …, max_hold}`` choices (this one included). Otherwise the
    action is the actor's plus Gaussian noise of scale ``noise``. ``p`` is set so that
    the long-run share of random choices is ε, as for an ε-greedy discrete level:
    ``p = ε / (E[n] (1 - ε) + ε)``. ``max_hold = 1`` is plain per-choice ε-uniform.
    Call :meth:`reset` at each episode start (a hold never crosses episodes).
    """

    def __init__(self, max_hold: int, noise: float) -> None:
        if max_hold < 1:
            raise ValueError(f"max_hold must be at least 1 choice, got {max_hold}")
        self.max_hold, self.noise = int(max_hold), float(noise)
        self.reset()

    def reset(self) -> None:
        self.held = 0.0
        self.left = 0  # choices the held random action still covers

    def start_probability(self, epsilon: float) -> float:
        mean_hold = (self.max_hold + 1) / 2.0
        return epsilon / (mean_hold * (1.0 - epsilon) + epsilon) if epsilon > 0 else 0.0

    def __call__(self, action: float, rng: np.random.Generator, epsilon: float) -> float:
        if self.left == 0 and rng.random() < self.start_probability(epsilon):
            self.held = float(rng.uniform(-1.0, 1.0))
            self.left = int(rng.integers(1, self.max_hold + 1))
        if self.left > 0:
            self.left -= 1
            return self.held
        return float(np.clip(action + rng.normal(0.0, self.noise), -1.0, 1.0))


def hold_choices(decisions_per_choice: int, hold_s: float = EXPLORE_HOLD_S) -> int:
    """The longest hold of :class:`ContinuousExploration`, in choices of a level that
    chooses every ``decisions_per_choice`` decisions."""
    return max(1, int(round(hold_s / (decisions_per_choice * DECISION_S))))


def critic_value(critic: nn.Module, state: np.ndarray, action: float) -> float:
    """Q(state, action) of a critic that reads ``[state, action]``."""
    with torch.no_grad():
        sa = torch.from_numpy(np.append(state, action).astype(np.float32))
        return float(critic(sa[None])[0, 0])


HISTORY_PADDING = ("zeros", "first")


def history_sequence(
    frames: Sequence[np.ndarray], length: int, padding: str = "zeros"
) -> np.ndarray:
    """The last ``length`` frames, oldest first, as one (length, dim) array. A shorter
    history (an episode's first decisions) is padded in front: with zeros, or with copies
    of its first frame (``"first"``, as gymnasium's ``FrameStackObservation`` pads with
    the reset observation), so that a learner does not see an empty road before the
    episode."""
    if padding not in HISTORY_PADDING:
        raise ValueError(f"unknown history padding {padding!r}; choose from {HISTORY_PADDING}")
    frames = list(frames)[-length:]
    seq = np.zeros((length, len(frames[0])), np.float32)
    seq[length - len(frames) :] = frames
    if padding == "first":
        seq[: length - len(frames)] = frames[0]
    return seq


def seed_torch(seed: int, threads: int) -> None:
    """Seed torch, fix its thread count (one thread keeps runs reproducible) and ask for
    deterministic kernels (warning where one has none; on the CPU they all do).

    Deterministic mode also fills every new tensor's memory with NaN by default, which
    catches kernels that read memory they never wrote; torch's own kernels write every
    element of their outputs, so the fill only costs time (about 5 % of a PER-HRL
    learning step) and is switched off."""
    torch.manual_seed(seed)
    torch.set_num_threads(int(threads))
    torch.use_deterministic_algorithms(True, warn_only=True)
    torch.utils.deterministic.fill_uninitialized_memory = False  # type: ignore[attr-defined]


def own_torch_stream() -> torch.Generator:
    """A learner's own torch random stream (the noise its updates draw), started where
    torch's global stream stands now, after the learner's networks were initialised
    from it: alone, a learner draws the numbers it drew from the global stream; in a
    seed batch each learner draws its own (one global stream cannot be S seeds')."""
    stream = torch.Generator()
    stream.set_state(torch.get_rng_state())
    return stream


def own_storage(state: dict) -> dict:
    """A state dict whose tensors each hold only their own values. A seed-batched
    learner's weights are views of the batch's stacked weights (``share_seed``), and
    ``torch.save`` writes a view's whole storage: every seed's weights in each seed's
    file, its bytes (and digest) depending on its batch mates."""
    return {k: v.clone() if torch.is_tensor(v) else v for k, v in state.items()}


def torch_save(obj, path, event: str = "file") -> None:
    """``torch.save`` through Python's file I/O: a full disk raises ``OSError`` (torch's
    own writer raises an opaque ``RuntimeError``), and a failed write leaves nothing
    under ``path``'s name (:func:`rampbench.files.write_bytes`)."""
    buffer = io.BytesIO()
    torch.save(obj, buffer)
    write_bytes(Path(path), buffer.getbuffer(), event)


def adam(params, lr: float) -> torch.optim.Adam:
    """Adam with torch's fused kernel: the same update as the per-parameter loop (up to
    float rounding) at a third of its cost on the CPU, where it ran at up to a quarter of
    a learning step (Robust-HRL's two LSTMs, benchmarks/training_speed.py)."""
    return torch.optim.Adam(params, lr=lr, fused=True)


def hard_update(target: nn.Module, source: nn.Module) -> None:
    target.load_state_dict(source.state_dict())


def soft_update(target: nn.Module, source: nn.Module, tau: float) -> None:
    """Polyak averaging: target <- (1 - tau) target + tau source. The same two
    elementwise operations as a loop over the parameters, in one call each."""
    t: list[torch.Tensor] = list(target.parameters())
    s: list[torch.Tensor] = list(source.parameters())
    if len(t) != len(s):
        raise ValueError("soft_update: target and source differ in their parameters")
    with torch.no_grad():
        torch._foreach_mul_(t, 1.0 - tau)
        torch._foreach_add_(t, s, alpha=tau)


@contextmanager
def frozen(module: nn.Module) -> Iterator[None]:
    """``module``'s parameters take no gradient in what is computed inside.

    A policy loss read through a critic then skips the critic's weight gradients: its
    optimizer never reads them (its next step starts from ``zero_grad``), and the
    gradient that reaches the policy is the same."""
    params = [p for p in module.parameters() if p.requires_grad]
    for p in params:
        p.requires_grad_(False)
    try:
        yield
    finally:
        for p in params:
            p.requires_grad_(True)


def lane_neighbours(obs: dict, lane: int) -> tuple[np.ndarray | None, np.ndarray | None]:
    """(leader row, follower row) of the sensed vehicles in ``lane`` (ego-relative)."""
    rows = obs["vehicles"][obs["mask"] > 0.5]
    rows = rows[np.round(rows[:, 6]).astype(int) == lane]
    ahead, behind = rows[rows[:, 0] > 0.0], rows[rows[:, 0] <= 0.0]
    lead = ahead[np.argmin(ahead[:, 0])] if len(ahead) else None
    lag = behind[np.argmax(behind[:, 0])] if len(behind) else None
    return lead, lag


def upper_mask(obs: dict) -> np.ndarray:
    """Feasible upper actions {keep, change} from the scenario's flat ``action_mask``
    (both where an observation has none)."""
    flat = obs.get("action_mask")
    if flat is None:
        return np.ones(2, dtype=bool)
    return np.asarray(flat).reshape(2, -1).max(axis=1) > 0.5


def speed_of(row: np.ndarray | None) -> float:
    return float(np.hypot(row[2], row[3])) if row is not None else 0.0


def ego_lanes(obs: dict) -> tuple[float, int, int]:
    """(ego speed, ego lane, lane one step toward the goal)."""
    ego = obs["ego"]
    lane = int(round(float(ego[EGO["lane_id"]])))
    return float(ego[EGO["speed"]]), lane, lane + int(ego[EGO["goal_direction"]])


def relation_features(obs: dict, safety_headway_s: float = 1.5) -> np.ndarray:
    """The 3 most relevant vehicles — leader in the ego lane, leader and follower in the
    target lane — as (speed, distance, distance / safety threshold, lane) each, scaled;
    absent vehicles sit ``FAR`` away at the ego's speed. (12,)"""
    v, lane, target = ego_lanes(obs)
    out = []
    for row, in_lane in (
        (lane_neighbours(obs, lane)[0], lane),
        (lane_neighbours(obs, target)[0], target),
        (lane_neighbours(obs, target)[1], target),
    ):
        dist = abs(float(row[0])) - VEHICLE_LENGTH if row is not None else FAR
        speed = speed_of(row) if row is not None else v
        threshold = max(5.0, safety_headway_s * max(v, speed))
        out += [speed / 30.0, min(dist, FAR) / 100.0, min(dist / threshold, 10.0), in_lane - lane]
    return np.asarray(out, dtype=np.float32)


def time_left(obs: dict) -> float:
    """The episode's time left, scaled (1 at the start of a 30 s episode). Every method's
    state carries it: the time limit is the task's failure and terminal, which is a
    Markov ending only for a learner that sees the clock (Pardo et al., ICML 2018)."""
    return float(obs["ego"][EGO["time_left"]]) / 30.0


def ego_features(obs: dict) -> np.ndarray:
    """Ego speed, lanes to the goal, lane-change availability, distances to the zone
    and to a dead end, and the time left, scaled. (7,)"""
    ego = obs["ego"]
    return np.asarray(
        [
            ego[EGO["speed"]] / 30.0,
            ego[EGO["lanes_to_goal"]],
            ego[EGO["can_change"]],
            np.clip(ego[EGO["to_zone_start"]] / 100.0, -5, 5),
            np.clip(ego[EGO["to_zone_end"]] / 100.0, -5, 5),
            np.clip(ego[EGO["to_dead_end"]] / 100.0, 0, 5),
            time_left(obs),
        ],
        dtype=np.float32,
    )


# the weight of the penalty on an actor's pre-tanh output (mean square), in the actor's
# loss: Q is of order 1 here, so at a pre-tanh output of 3 (tanh 0.995) the penalty's pull
# is 0.006, small beside a critic with a slope, and at 30 it is 0.06 — enough to bring an
# output deep in tanh's flat tail, where the critic's gradient is zero, back to where
# the critic can move it (HER's ``action_l2`` is the same idea on the squashed action)
PREACT_PENALTY = 1e-3


def actor_objective(actor: nn.Sequential, critic: nn.Module, s: torch.Tensor,
                    penalty: float) -> torch.Tensor:  # fmt: skip
    """DDPG / TD3's actor loss, −Q(s, π(s)), plus ``penalty`` times the mean square of
    the actor's pre-tanh output (``actor`` ends in ``nn.Tanh``); means over the batch
    (..., B, in): for S stacked seeds, (S,) losses."""
    pre = actor[:-1](s)
    q = critic(torch.cat([s, torch.tanh(pre)], -1))
    return -q.mean(dim=(-2, -1)) + penalty * pre.pow(2).mean(dim=(-2, -1))


def gap_is_dangerous(obs: dict, min_ttc_s: float = 3.0, min_gap_m: float = 5.0) -> bool:
    """A lane change toward the goal would be unsafe now: not possible here, or a lead or
    lag gap in the target lane under ``min_gap_m`` or closing with TTC under ``min_ttc_s``."""
    ego = obs["ego"]
    if ego[EGO["can_change"]] < 0.5:
        return True
    v, _, target = ego_lanes(obs)
    lead, lag = lane_neighbours(obs, target)
    if lead is not None:
        gap = float(lead[0]) - VEHICLE_LENGTH
        closing = v - speed_of(lead)
        if gap < min_gap_m or (closing > 0 and gap / closing < min_ttc_s):
            return True
    if lag is not None:
        gap = -float(lag[0]) - VEHICLE_LENGTH
        closing = speed_of(lag) - v
        if gap < min_gap_m or (closing > 0 and gap / closing < min_ttc_s):
            return True
    return False


class EpisodeReturns:
    """Sums rewards per episode from ``observe`` calls (for reward-driven schedules)."""

    def __init__(self) -> None:
        self.current = 0.0
        self.finished: list[float] = []

    def add(self, reward: float, done: bool) -> None:
        self.current += float(reward)
        if done:
            self.finished.append(self.current)
            self.current = 0.0


class TorchStateMixin:
    """save / load / checkpoint for methods whose state is torch modules, optimizers,
    replay buffers and a few plain attributes.

    A method lists the modules its policy needs (``POLICY_MODULES``), which target
    networks follow which module (``TARGETS``: target -> source) and its plain state
    (``STATE_ATTRS``: counters, ε, ...). Modules, optimizers and buffers are found among
    its attributes; random states (numpy generator, torch's global stream and a
    learner's own torch streams) are always included.
    """

    POLICY_MODULES: tuple[str, ...] = ()
    TARGETS: dict[str, str] = {}
    STATE_ATTRS: tuple[str, ...] = ()

    def _owned(self, kind: type) -> dict:
        return {k: v for k, v in vars(self).items() if isinstance(v, kind)}

    def save(self, path) -> None:
        blob = {"method": self.name, "config": self.config}  # type: ignore[attr-defined]
        blob.update({k: own_storage(getattr(self, k).state_dict()) for k in self.POLICY_MODULES})
        torch_save(blob, path)

    def load(self, path) -> None:
        blob = torch.load(path, map_location="cpu", weights_only=False)
        for k in self.POLICY_MODULES:
            getattr(self, k).load_state_dict(blob[k])
        for target, source in self.TARGETS.items():
            hard_update(getattr(self, target), getattr(self, source))

    def checkpoint_state(self) -> dict:
        from rampbench.agents.replay import ReplayBuffer

        state: dict[str, object] = {
            k: own_storage(m.state_dict()) for k, m in self._owned(nn.Module).items()
        }
        state.update({k: o.state_dict() for k, o in self._owned(torch.optim.Optimizer).items()})
        state.update({k: r.state() for k, r in self._owned(ReplayBuffer).items()})
        state.update({k: getattr(self, k) for k in self.STATE_ATTRS})
        state["rng"] = self.rng.bit_generator.state  # type: ignore[attr-defined]
        state["torch_rng"] = torch.get_rng_state()
        state.update({k: g.get_state() for k, g in self._owned(torch.Generator).items()})
        return state

    def restore_checkpoint(self, state: dict) -> None:
        from rampbench.agents.replay import ReplayBuffer

        for k, m in self._owned(nn.Module).items():
            m.load_state_dict(state[k])
        for k, o in self._owned(torch.optim.Optimizer).items():
            o.load_state_dict(state[k])
        for k, r in self._owned(ReplayBuffer).items():
            r.restore(state[k])
        for k in self.STATE_ATTRS:
            setattr(self, k, state[k])
        self.rng.bit_generator.state = state["rng"]  # type: ignore[attr-defined]
        torch.set_rng_state(state["torch_rng"])
        for k, g in self._owned(torch.Generator).items():
            g.set_state(state[k])
