"""Seeds trained together (rampbench.seed_batch, rampbench.features.stacked): the
stacked layers and optimizer against the single ones, a seed in a batch against the same
seed alone, determinism, a kill and a resume, a seed that stops early."""

import copy
import csv
import json

import numpy as np
import pytest
import torch

from rampbench.agents.base import get_method
from rampbench.agents.per_hrl import PERHRL, HierarchicalQNet, batch_tensors, td_losses
from rampbench.agents.replay import ReplayBuffer
from rampbench.config import EnvSettings
from rampbench.features.observation import feature_dim
from rampbench.features.stacked import SeedAdam, per_seed_norms, seed_state, stack_modules
from rampbench.seed_batch import train_seeds
from rampbench.training import build_method, train

ENV = EnvSettings(scenario="cut-in", density="medium")
FAST = {"learning_starts": 64}
WALL = ("wall_time_s", "episode_time_s")


def _batch(s: int, b: int, n: int) -> tuple[dict, np.ndarray]:
    rng = np.random.default_rng(0)
    f = feature_dim(n)
    seq = rng.normal(size=(s, b, 4, f)).astype(np.float32)
    next_seq = np.concatenate([seq[:, :, 1:], rng.normal(size=(s, b, 1, f))], 2)
    batch = {"seq": seq, "next_seq": next_seq.astype(np.float32),
             "upper": rng.integers(0, 2, (s, b)), "lower": rng.integers(0, 3, (s, b)),
             "reward": rng.normal(size=(s, b)).astype(np.float32),
             "done": (rng.random((s, b)) < 0.1).astype(np.float32),
             "next_change_ok": rng.integers(0, 2, (s, b)).astype(np.float32)}  # fmt: skip
    return batch, rng.random((s, b))


@pytest.mark.parametrize("switches", [{}, {"use_gat": False}, {"use_lstm": False},
                                      {"use_safety_field": False}])  # fmt: skip
def test_stacked_networks_compute_each_seeds_loss_and_gradient(switches):
    """stack_modules: S seeds' PER-HRL networks as one give each seed's own losses and
    gradients (float rounding apart), and each seed's state back in the single format."""
    torch.manual_seed(0)
    config, n, s = {**PERHRL.default_config(), **switches}, 6, 3
    nets = [HierarchicalQNet(n, config) for _ in range(s)]
    targets = [copy.deepcopy(net) for net in nets]
    stacked, stacked_target = stack_modules(nets), stack_modules(targets)
    b, w = _batch(s, 16, n)
    loss_u, loss_l, td_u, _ = td_losses(stacked, stacked_target, batch_tensors(b, w), 0.99)
    (loss_u + loss_l).sum().backward()
    grads = dict(stacked.named_parameters())
    for k in range(s):
        one = {key: v[k] for key, v in b.items()}
        u, l, td, _ = td_losses(nets[k], targets[k], batch_tensors(one, w[k]), 0.99)
        (u + l).backward()
        total = float((loss_u + loss_l)[k].detach())
        assert float((u + l).detach()) == pytest.approx(total, rel=1e-5)
        assert torch.allclose(td, td_u[k], atol=1e-5)
        for name, p in nets[k].named_parameters():
            if p.grad is not None:
                scale = float(p.grad.abs().max()) + 1e-12
                assert float((p.grad - grads[name].grad[k]).abs().max()) / scale < 1e-4, name
        state = seed_state(stacked, k)
        assert state.keys() == nets[k].state_dict().keys()
        assert all(torch.equal(state[key], v) for key, v in nets[k].state_dict().items())


def test_seed_adam_is_torch_adam_per_seed_and_leaves_inactive_seeds_untouched():
    torch.manual_seed(1)
    s = 3
    stacked = torch.nn.Parameter(torch.randn(s, 5, 4))
    singles = [torch.nn.Parameter(stacked[k].detach().clone()) for k in range(s)]
    adam = SeedAdam([stacked], 1e-3, s)
    torch_adams = [torch.optim.Adam([p], lr=1e-3) for p in singles]
    for step in range(60):
        g = torch.randn(s, 5, 4)
        stacked.grad = g.clone()
        active = torch.tensor([True, step % 3 != 0, True])
        before = stacked.detach()[1].clone()
        adam.step(active)
        if not bool(active[1]):
            assert torch.equal(stacked.detach()[1], before)
        for k in range(s):
            if bool(active[k]):
                singles[k].grad = g[k].clone()
                torch_adams[k].step()
    for k in range(s):
        assert torch.allclose(stacked.detach()[k], singles[k].detach(), atol=1e-6)
        state = adam.seed_state_dict(k, torch_adams[k].state_dict())
        assert float(state["state"][0]["step"]) == float(torch_adams[k].state[singles[k]]["step"])
    fresh = SeedAdam([torch.nn.Parameter(torch.zeros(s, 5, 4))], 1e-3, s)
    fresh.load_seed_state(2, adam.seed_state_dict(2, torch_adams[2].state_dict()))
    assert torch.equal(fresh.exp_avg[0][2], adam.exp_avg[0][2])
    assert float(fresh.steps[2]) == float(adam.steps[2]) and float(fresh.steps[0]) == 0.0


def test_per_seed_norms_are_each_seeds_clip_norm():
    grads = [torch.randn(3, 4, 5), torch.randn(3, 7)]
    norms = per_seed_norms(grads)
    for k in range(3):
        total = torch.linalg.vector_norm(torch.stack([g[k].norm() for g in grads]))
        assert float(norms[k]) == pytest.approx(float(total), rel=1e-6)


def _rows(folder) -> list[dict]:
    with open(folder / "train_episodes.csv", newline="", encoding="utf-8") as fh:
        return [{k: v for k, v in r.items() if k not in WALL} for r in csv.DictReader(fh)]


def _weights(folder, name="last_policy.pt", module="net") -> dict:
    return torch.load(folder / name, map_location="cpu", weights_only=False)[module]


def _all_weights(folder, method: str, name="last_policy.pt") -> dict:
    """Every policy module's weights, keyed module.parameter."""
    blob = torch.load(folder / name, map_location="cpu", weights_only=False)
    return {f"{m}.{k}": v for m in get_method(method).POLICY_MODULES for k, v in blob[m].items()}


def test_a_seed_in_a_batch_equals_the_same_seed_alone(tmp_path):
    """Three seeds trained together against each trained alone, over their first 100-odd
    updates: the same episodes, outcomes and decisions, the losses and weights within
    float32 rounding (a batched product sums in another order; over a whole run the
    differences grow as any two float computations of a learning run do)."""
    seeds = [0, 1, 2]
    kw = {
        "episodes": 4,
        "method_config": {**FAST, "train_every": 1},
        "validate_every": 2,
        "validate_episodes": 2,
    }
    batch = [tmp_path / "batch" / f"seed{s}" for s in seeds]
    assert train_seeds("per-hrl", ENV, batch, seeds, **kw) == [None, None, None]
    for s, folder in zip(seeds, batch, strict=True):
        alone = train("per-hrl", ENV, tmp_path / "alone" / f"seed{s}", s, **kw)
        a, b = _rows(alone), _rows(folder)
        assert len(a) == len(b) == 4
        assert sum(int(r["updates"]) for r in a) >= 100
        for ra, rb in zip(a, b, strict=True):
            for key in ("seed", "outcome", "decisions", "updates", "lane_changes"):
                assert ra[key] == rb[key], key
            if ra["loss"] != "nan":
                assert float(ra["loss"]) == pytest.approx(float(rb["loss"]), rel=1e-4)
        wa, wb = _weights(alone), _weights(folder)
        for k in wa:  # each tensor within 0.5 % of its norm (docs/scaling.md)
            assert float((wa[k] - wb[k]).norm()) <= 5e-3 * float(wa[k].norm()) + 1e-6, k
        chosen = [json.loads((f / "selection.json").read_text()) for f in (folder, alone)]
        for c in chosen:  # the weights' digest: float rounding apart, as the weights
            c.pop("policy_sha256")
        assert chosen[0] == chosen[1]
        assert sorted(p.name for p in folder.iterdir()) == sorted(p.name for p in alone.iterdir())
        # a seed's policy file holds its own weights only, as a seed trained alone
        size = (folder / "policy.pt").stat().st_size
        assert size == (alone / "policy.pt").stat().st_size


def _filled_learners(method: str, seeds: list[int], config: dict) -> list:
    """Learners of ``method`` whose buffers hold 200 made-up transitions each."""
    rng = np.random.default_rng(0)
    config = {k: v for k, v in config.items() if k in get_method(method).default_config()}
    agents = [build_method(method, ENV, None, s, config)[0] for s in seeds]
    for agent in agents:
        for buffer in (v for v in vars(agent).values() if isinstance(v, ReplayBuffer)):
            for _ in range(200):
                row = {}
                for key, column in buffer.data.items():
                    shape, kind = column.shape[1:], column.dtype
                    if kind == np.int64:  # actions: 0 or 1 at every level
                        row[key] = rng.integers(0, 2, size=shape)
                    elif key in ("done", "next_change_ok"):
                        row[key] = np.float32(rng.random() < (0.1 if key == "done" else 0.7))
                    elif key == "discount":
                        row[key] = np.float32(0.0 if rng.random() < 0.1 else 0.99)
                    elif key == "mask2":
                        row[key] = np.array([1.0, float(rng.random() < 0.7)], np.float32)
                    else:
                        row[key] = rng.normal(size=shape).astype(np.float32)
                buffer.add(**row)
    return agents


@pytest.mark.parametrize("method", ["per-hrl", "robust-hrl", "d3qn-ddpg", "hids-drl"])
def test_a_batched_learners_first_100_updates_are_each_seeds_own(method):
    """Every batched learner on the same buffers as its learners alone: 100 updates of
    three seeds (one of them idle every third update), each update's losses within
    float32 rounding of the seed's own, and the weights at the end."""
    # PER-HRL with uniform replay here: its priorities (eqs. 5-6) weigh a sample's two
    # TD errors by how much each changed since its last visit, a ratio of two small
    # differences where they barely changed, so a rounding-level difference in the
    # weights moves a priority, and soon a sampled index (docs/scaling.md); its
    # prioritized batches are checked in whole episodes above
    agents = _filled_learners(method, [0, 1, 2], {"prioritized": False})
    alone = [copy.deepcopy(a) for a in agents]
    batch = get_method(method).batched(agents)
    for update in range(100):
        due = [0, 1] if update % 3 == 0 else [0, 1, 2]
        together = batch.learn(due)
        for k in due:
            single = alone[k].learn()
            assert together[k].keys() == single.keys()
            for key, value in single.items():
                assert together[k][key] == pytest.approx(value, rel=5e-3, abs=1e-4), (update, key)
    for k, (a, b) in enumerate(zip(alone, agents, strict=True)):
        batch.sync(k)
        assert a.updates == b.updates
        for name in get_method(method).POLICY_MODULES:
            wa, wb = getattr(a, name).state_dict(), getattr(b, name).state_dict()
            for x in wa:  # each tensor within 0.5 % of its norm (a weight whose gradient
                # is zero up to rounding can take Adam steps of either sign: docs/scaling.md)
                assert float((wa[x] - wb[x]).norm()) <= 5e-3 * float(wa[x].norm()) + 1e-6, x
        for opt in batch.optimizers:
            sa, sb = getattr(a, opt).state_dict()["state"], getattr(b, opt).state_dict()["state"]
            assert all(float(sa[i]["step"]) == float(sb[i]["step"]) for i in sa)


@pytest.mark.parametrize(
    ("method", "config"),
    [("robust-hrl", {**FAST, "train_every": 1}), ("d3qn-ddpg", {"learning_starts": 32}),
     ("hids-drl", {"learning_starts": 32, "ids_every": 1})],
)  # fmt: skip
def test_a_baseline_seed_in_a_batch_plays_the_episodes_it_plays_alone(tmp_path, method, config):
    """Every batched baseline in whole episodes, two seeds together against each alone:
    the same episodes, decisions and updates (each learner acts on the batch's current
    weights, draws its own noise); the losses of the rows within the first 100-odd
    updates within float32 rounding. (Later, rounding grows as between any two float
    computations of a learning run: Adam turns a gradient that is zero up to rounding
    into a full step of either sign.)"""
    seeds = [0, 1]
    kw = {"episodes": 4, "method_config": config, "validate_every": 2, "validate_episodes": 1}
    batch = [tmp_path / "batch" / f"seed{s}" for s in seeds]
    assert train_seeds(method, ENV, batch, seeds, **kw) == [None, None]
    for s, folder in zip(seeds, batch, strict=True):
        alone = train(method, ENV, tmp_path / "alone" / f"seed{s}", s, **kw)
        a, b = _rows(alone), _rows(folder)
        assert sum(int(r["updates"]) for r in a) >= 100
        updates = 0
        for ra, rb in zip(a, b, strict=True):
            for key in ("seed", "outcome", "decisions", "updates", "lane_changes"):
                assert ra[key] == rb[key], key
            if ra["loss"] != "nan" and updates < 100:
                assert float(ra["loss"]) == pytest.approx(float(rb["loss"]), rel=5e-3, abs=1e-6)
            updates += int(ra["updates"])
        assert _all_weights(alone, method).keys() == _all_weights(folder, method).keys()
        assert sorted(p.name for p in folder.iterdir()) == sorted(p.name for p in alone.iterdir())


@pytest.mark.parametrize(
    ("method", "config"), [("per-hrl", FAST), ("hids-drl", {"learning_starts": 32})]
)
def test_the_same_batch_gives_the_same_files_and_a_resume_after_a_kill_too(
    tmp_path, method, config
):
    """Two runs of one batch write identical files (wall times apart); a batch stopped
    part-way (its seeds at different episodes, one of them left alone in the batch after
    the resume) and resumed gives them as well (HIDS-DRL:
    its learners' own torch streams are in their checkpoints)."""
    seeds = [4, 5]
    kw = {"episodes": 4, "method_config": config, "checkpoint_every": 1}
    first = [tmp_path / "a" / f"seed{s}" for s in seeds]
    second = [tmp_path / "b" / f"seed{s}" for s in seeds]
    killed = [tmp_path / "c" / f"seed{s}" for s in seeds]
    train_seeds(method, ENV, first, seeds, **kw)
    train_seeds(method, ENV, second, seeds, **kw)

    def kill(k: int, done: int, total: int, row: dict) -> None:
        if k == 0 and done == 2:
            raise KeyboardInterrupt  # seed 4 after its 2nd episode, seed 5 wherever it is

    with pytest.raises(KeyboardInterrupt):
        train_seeds(method, ENV, killed, seeds, progress=kill, **kw)
    assert not (killed[0] / "selection.json").exists()
    train_seeds(method, ENV, killed, seeds, resume=True, **kw)
    for a, b, c in zip(first, second, killed, strict=True):
        assert _rows(a) == _rows(b) == _rows(c)
        for name in ("last_policy.pt", "policy.pt"):
            wa, wb, wc = (_all_weights(x, method, name) for x in (a, b, c))
            assert all(torch.equal(wa[k], wb[k]) and torch.equal(wa[k], wc[k]) for k in wa)


def test_one_seed_is_the_single_seed_path(tmp_path):
    """A batch of one is :func:`train` itself: the same files, to the bit."""
    kw = {"episodes": 3, "method_config": FAST}
    train_seeds("per-hrl", ENV, [tmp_path / "batch"], [7], **kw)
    train("per-hrl", ENV, tmp_path / "alone", 7, **kw)
    assert _rows(tmp_path / "batch") == _rows(tmp_path / "alone")
    wa, wb = _weights(tmp_path / "batch"), _weights(tmp_path / "alone")
    assert all(torch.equal(wa[k], wb[k]) for k in wa)


def test_a_seed_whose_loss_is_not_finite_stops_and_the_others_finish(tmp_path, monkeypatch):
    seeds = [0, 1]
    folders = [tmp_path / f"seed{s}" for s in seeds]
    original = PERHRL.remember

    def poisoned(self, obs, action, reward, *rest):
        return original(self, obs, action, float("nan") if self.seed == 1 else reward, *rest)

    monkeypatch.setattr(PERHRL, "remember", poisoned)
    errors = train_seeds("per-hrl", ENV, folders, seeds, episodes=3, method_config=FAST)
    assert errors[0] is None and (folders[0] / "selection.json").exists()
    assert errors[1] is not None and "loss is nan" in str(errors[1])
    assert not (folders[1] / "selection.json").exists()
