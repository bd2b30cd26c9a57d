"""Safety field (eqs. 1-4), graph attention and the encoder switches."""

import math

import numpy as np
import pytest
import torch

from rampbench.features import safety_field as sf
from rampbench.features.encoder import Encoder
from rampbench.features.gat import GraphAttention
from rampbench.features.observation import feature_dim, featurize
from rampbench.scenarios import make

C = sf.default_config()


def test_lane_field_by_hand():
    # marking at y=2 (solid, M=1), D=4, k=2: at y=0 (lane centre) 0; at y=1: (2-1)^2 = 1;
    # on the marking: (2-0)^2 = 4; dashed weighs M_dashed.
    y = np.array([0.0, 1.0, 2.0, 5.0])
    e = sf.lane_field(y, np.array([2.0]), np.array([True]), C)
    np.testing.assert_allclose(e, [0.0, 1.0, 4.0, 0.0])
    dashed = sf.lane_field(np.array([2.0]), np.array([2.0]), np.array([False]), C)
    assert dashed[0] == pytest.approx(4.0 * C["M_dashed"]) and dashed[0] < 4.0


def test_static_field_by_hand_and_clipped():
    statics = np.array([[10.0, 0.0, 2.0]])  # a 2 m obstacle: M_s = 2 x 2 = 4 m^2
    e = sf.static_field(np.array([[0.0, 0.0], [8.0, 0.0], [10.0, 0.0]]), statics,
                        np.array([1.0]), C)  # fmt: skip
    np.testing.assert_allclose(e, [4.0 / 10.0, 4.0 / 2.0, 4.0 / 1.0])  # d clipped at 1 m
    assert sf.static_field(np.zeros((1, 2)), statics, np.array([0.0]), C)[0] == 0.0  # masked


def test_kinematic_field_by_hand_and_direction():
    k1, k2 = C["k_k1"], C["k_k2"]
    base = C["vehicle_area"] * (1.0 / 10.0) ** k1  # M_k (1/d)^k1 at 10 m
    car = np.array([[0.0, 0.0, 20.0, 0.0]])
    ahead, behind = np.array([[10.0, 0.0]]), np.array([[-10.0, 0.0]])
    e_ahead = sf.kinematic_field(ahead, car, np.array([1.0]), C)[0]
    e_behind = sf.kinematic_field(behind, car, np.array([1.0]), C)[0]
    assert e_ahead == pytest.approx(base * math.exp(k2 * 20.0))
    assert e_behind == pytest.approx(base * math.exp(-k2 * 20.0))
    side = sf.kinematic_field(np.array([[0.0, 10.0]]), car, np.array([1.0]), C)[0]
    assert side == pytest.approx(base)  # cos θ = 0
    far = sf.kinematic_field(np.array([[40.0, 0.0]]), car, np.array([1.0]), C)[0]
    assert far < e_ahead  # decreasing with distance
    assert np.isfinite(sf.kinematic_field(np.zeros((1, 2)), car, np.array([1.0]), C)).all()
    # on the velocity relative to the ego: a car at the ego's speed adds its distance term
    same = sf.kinematic_field(ahead, car, np.array([1.0]), C, np.array([20.0, 0.0]))[0]
    assert same == pytest.approx(base)


def _scene(goal: int, cars: list[tuple[float, float, float]], ego_speed: float = 25.0):
    """A hand-made observation: the ego at a lane centre at ``ego_speed``, the goal one
    lane toward ``goal`` (±1), ``cars`` as (dx, dy, vx)."""
    env = make("cut-out")
    obs, _ = env.reset(seed=0)
    obs = {k: v.copy() for k, v in obs.items()}
    ego = obs["ego"]
    for name, value in (("speed", ego_speed), ("vx", ego_speed), ("vy", 0.0), ("lane_offset", 0.0),
                        ("goal_direction", goal), ("lane_id", 1.0)):  # fmt: skip
        ego[sf.EGO[name]] = value
    obs["vehicles"][:] = 0.0
    obs["mask"][:] = 0.0
    obs["statics_mask"][:] = 0.0
    for i, (dx, dy, vx) in enumerate(cars):
        obs["vehicles"][i, :4] = (dx, dy, vx, 0.0)
        obs["vehicles"][i, 6] = 1.0 + round(dy / 4.0)
        obs["mask"][i] = 1.0
    return obs


def _named(features: np.ndarray) -> dict[str, float]:
    return dict(zip(sf.FIELD_FEATURES, features.tolist(), strict=True))


def test_field_a_car_alongside_in_the_target_lane_outweighs_an_open_gap():
    alongside = _named(sf.field_features(_scene(+1, [(0.0, 4.0, 25.0)])))
    open_gap = _named(sf.field_features(_scene(+1, [(40.0, 4.0, 25.0), (-60.0, 4.0, 25.0)])))
    for key in ("E_target_alongside", *(f"E_change_{c}_{t}s" for c in sf.CLASSES
                                        for t in (1, 2, 3))):  # fmt: skip
        assert alongside[key] > open_gap[key], key


def test_field_a_closing_leader_scores_above_a_same_speed_one():
    closing = _named(sf.field_features(_scene(+1, [(20.0, 0.0, 15.0)])))
    same = _named(sf.field_features(_scene(+1, [(20.0, 0.0, 25.0)])))
    assert closing["E_k_ego"] > same["E_k_ego"]
    for c in sf.CLASSES:
        assert closing[f"E_keep_{c}_2s"] > same[f"E_keep_{c}_2s"]


def test_field_tells_left_from_right():
    """A car beside the ego toward the goal and the same car on the other side give
    different features; a mirrored goal mirrors them."""
    toward = sf.field_features(_scene(+1, [(0.0, 4.0, 25.0)]))
    away = sf.field_features(_scene(+1, [(0.0, -4.0, 25.0)]))
    assert not np.allclose(toward, away)
    a, b = _named(toward), _named(away)
    assert a["E_target_alongside"] > b["E_target_alongside"]
    assert b["E_other_alongside"] > a["E_other_alongside"]


def test_field_features_and_grid_on_a_scene():
    env = make("cut-in", {"obstacle": True})
    obs, _ = env.reset(seed=0)
    f = sf.field_features(obs)
    assert f.shape == (len(sf.FIELD_FEATURES),) and np.isfinite(f).all() and (f >= 0).all()
    assert f[0] == pytest.approx(np.log1p(np.expm1(f[1:4]).sum()), rel=1e-5)  # E = sum
    grid = sf.field_grid(obs, np.linspace(-50, 50, 21), np.linspace(-10, 10, 9))
    assert grid.shape == (9, 21) and np.isfinite(grid).all()


def test_gat_masks_padded_nodes():
    torch.manual_seed(0)
    layer = GraphAttention(8, 4, heads=2)
    x = torch.randn(1, 5, 8)
    mask = torch.tensor([[1.0, 1.0, 1.0, 0.0, 0.0]])
    out, attn = layer(x, mask)
    assert out.shape == (1, 5, 8) and attn.shape == (1, 2, 5, 5)
    assert torch.all(attn[..., 3:] == 0)  # no attention to padding
    np.testing.assert_allclose(attn[0, :, :3].sum(-1).detach().numpy(), 1.0, rtol=1e-5)
    x2 = x.clone()
    x2[0, 3:] = 100.0  # changing padded nodes changes nothing for the valid ones
    out2, _ = layer(x2, mask)
    torch.testing.assert_close(out[0, :3], out2[0, :3])
    ego_only, ego_attn = layer(x, mask, queries=1)  # the encoder's shortcut: same ego row
    torch.testing.assert_close(ego_only[:, 0], out[:, 0])
    torch.testing.assert_close(ego_attn[:, :, 0], attn[:, :, 0])


def test_gat_equals_the_direct_form_of_the_layer():
    """GATv2: e_ij = a · LeakyReLU(W_q h_i + W_k h_j), softmax over valid j, Σ α W_k h_j."""
    torch.manual_seed(1)
    layer = GraphAttention(8, 4, heads=3)
    x, mask = torch.randn(6, 7, 8), (torch.rand(6, 7) > 0.4).float()
    mask[:, 0] = 1.0
    q = layer.query(x).view(6, 7, 3, 4)
    k = layer.key(x).view(6, 7, 3, 4)
    e = torch.zeros(6, 3, 7, 7)
    for i in range(7):
        for j in range(7):
            pair = torch.nn.functional.leaky_relu(q[:, i] + k[:, j], 0.2)  # (B, H, D)
            e[:, :, i, j] = (pair * layer.attend).sum(-1)
    e = e.masked_fill(mask[:, None, None, :] < 0.5, float("-inf"))
    attn = torch.softmax(e, dim=-1)
    direct = torch.nn.functional.elu(torch.einsum("bhij,bjhd->bihd", attn, k).reshape(6, 7, 12))
    out, got_attn = layer(x, mask)
    torch.testing.assert_close(got_attn, attn)
    torch.testing.assert_close(out, direct)
    ego, _ = layer(x, mask, queries=1)
    torch.testing.assert_close(ego[:, 0], direct[:, 0])


@pytest.mark.parametrize("seeds", [None, 3])
def test_the_ego_kernel_gives_the_torch_forms_values_and_gradients(seeds):
    """The encoder's one-query attention (``attention_kernel``) against the layer's torch
    form (all queries), one network and S stacked, with a padded step (no valid node)."""
    from rampbench.features.stacked import stack_modules

    torch.manual_seed(3)
    layers = [GraphAttention(14, 32, heads=2) for _ in range(seeds or 1)]
    layer = stack_modules(layers) if seeds else layers[0]
    lead = (seeds, 8, 4) if seeds else (8, 4)
    x = torch.randn(*lead, 17, 14, requires_grad=True)
    mask = (torch.rand(*lead, 17) > 0.4).float()
    mask[..., 0] = 1.0
    mask[..., 1, :] = 0.0  # an episode's padding: no node at all
    ego, ego_attn = layer(x, mask, queries=1)
    full, attn = layer(x, mask)
    torch.testing.assert_close(ego[..., 0, :], full[..., 0, :])
    torch.testing.assert_close(ego_attn[..., 0, :], attn[..., 0, :])
    assert torch.all(ego_attn[..., 1, :, :, :] == 0) and torch.all(ego[..., 1, :, :] == 0)
    weights = torch.randn_like(ego)
    wrt = [x, *layer.parameters()]
    got = torch.autograd.grad((ego * weights).sum(), wrt)
    want = torch.autograd.grad((full[..., :1, :] * weights).sum(), wrt)
    for g, w in zip(got, want, strict=True):
        torch.testing.assert_close(g, w, rtol=1e-4, atol=1e-5)


def test_the_ego_kernel_computes_a_row_alike_in_any_batch():
    """A row reads no other row: a seed's rows give the same bits alone and among others
    (what lets a seed compute alike alone and in a seed batch)."""
    from rampbench.features.attention_kernel import EgoAttention

    torch.manual_seed(4)
    q, k = torch.randn(12, 2, 32), torch.randn(12, 17, 2, 32)
    a, mask = torch.randn(3, 2, 32), (torch.rand(12, 17) > 0.3).float()
    out, attn = EgoAttention.apply(q, k, a, mask, 0.2)  # 3 seeds of 4 rows
    alone, alone_attn = EgoAttention.apply(q[4:8], k[4:8], a[1:2], mask[4:8], 0.2)
    assert torch.equal(out[4:8], alone) and torch.equal(attn[4:8], alone_attn)


def test_gat_attention_depends_on_the_query():
    """Unlike GAT's static attention, two queries may rank the same neighbours
    differently: the ranking of the ego depends on what the neighbours are relative to it."""
    torch.manual_seed(2)
    layer = GraphAttention(4, 8, heads=1)
    x = torch.randn(64, 6, 4)
    _, attn = layer(x, torch.ones(64, 6))
    ranks = attn[:, 0].argsort(dim=-1)  # (B, Q, M) orderings per query
    assert (ranks != ranks[:, :1]).any()


def test_node_features_are_relative_to_the_ego():
    from rampbench.features.observation import NODE_FEATURES, node_features

    obs = _scene(+1, [(12.0, 4.0, 20.0), (-30.0, 0.0, 30.0)])
    nodes = node_features(obs)
    col = {n: i for i, n in enumerate(NODE_FEATURES)}
    lead, lag = nodes[1], nodes[2]
    assert lead[col["lane_target"]] == 1 and lead[col["lane_same"]] == 0
    assert lag[col["lane_same"]] == 1
    assert lead[col["gap"]] == pytest.approx((12.0 - 5.0) / 20.0)
    assert lead[col["dvx"]] == pytest.approx(-0.5)  # 5 m/s slower than the ego
    assert lead[col["ttc"]] == pytest.approx(7.0 / 5.0 / 10.0)  # 7 m closing at 5 m/s
    assert lag[col["ttc"]] == pytest.approx(25.0 / 5.0 / 10.0)
    assert np.all(nodes[3:] == 0)  # padding


@pytest.mark.parametrize("switch", ["use_gat", "use_safety_field", "use_lstm"])
def test_each_switch_changes_the_network(switch):
    env = make("cut-in")
    obs, _ = env.reset(seed=0)
    n = len(obs["mask"])
    seq = torch.from_numpy(np.stack([featurize(obs)] * 4))[None]
    torch.manual_seed(0)
    full = Encoder(n)
    torch.manual_seed(0)
    ablated = Encoder(n, **{switch: False})
    names_full = {k: tuple(v.shape) for k, v in full.named_parameters()}
    names_ablated = {k: tuple(v.shape) for k, v in ablated.named_parameters()}
    assert names_full != names_ablated
    assert full(seq).shape == ablated(seq).shape == (1, 64)
    assert not torch.allclose(full(seq), ablated(seq))
    assert featurize(obs).shape == (feature_dim(n),)


@pytest.mark.parametrize("switches", [{}, {"use_gat": False}, {"use_lstm": False}])
def test_shifted_histories_share_frames_and_equal_two_passes(switches):
    """``forward_shifted`` (PER-HRL's learning step) equals ``forward(seq)`` and
    ``forward(next_seq)`` to the bit, gradients included, whether or not the next history
    is the shifted one; the shared frames' step features are computed once."""
    n, t, b = 6, 4, 16
    torch.manual_seed(3)
    enc = Encoder(n, **switches)
    frames = torch.randn(b, t + 1, feature_dim(n))
    frames[..., enc.parts["mask"]] = (torch.rand(b, t + 1, n + 1) > 0.3).float()
    seq, shifted = frames[:, :-1], frames[:, 1:]
    unrelated = torch.randn_like(seq)
    for next_seq in (shifted, unrelated):
        enc.zero_grad()
        z, next_z = enc.forward_shifted(seq, next_seq)
        z.square().sum().backward()
        grads = [p.grad.clone() for p in enc.parameters() if p.grad is not None]
        assert not next_z.requires_grad
        enc.zero_grad()
        z_ref = enc(seq)
        z_ref.square().sum().backward()
        with torch.no_grad():
            next_ref = enc(next_seq)
        assert torch.equal(z, z_ref) and torch.equal(next_z, next_ref)
        ref_grads = [p.grad for p in enc.parameters() if p.grad is not None]
        assert all(torch.equal(g, r) for g, r in zip(grads, ref_grads, strict=True))
    if enc.use_lstm:  # the shifted pair computes T + 1 frames' features, not 2 T
        rows = []
        step_features = enc.step_features
        enc.step_features = lambda flat: rows.append(flat.shape[:-1].numel()) or step_features(flat)
        enc.forward_shifted(seq, shifted)
        assert sum(rows) == b * (t + 1)


def test_compiled_field_values_equal_the_numpy_formulas_to_the_bit():
    """field_kernel against the numpy formulas (the oracle): real observations of both
    scenarios with the obstacle, then random scenes — vehicles on the sample points and
    at rest relative to the ego, masked rows, 1 to 16 vehicles (numpy's pairwise sums
    start at 8 terms) — under the default constants and others (exponents numpy
    fast-paths or not)."""
    observations = []
    for scenario in ("cut-in", "cut-out"):
        env = make(scenario, {"obstacle": True})
        for seed in range(2):
            obs, _ = env.reset(seed=seed)
            for _ in range(25):
                observations.append(obs)
                obs, _, terminated, truncated, _ = env.step(env.action_space.sample())
                if terminated or truncated:
                    break
    rng = np.random.default_rng(7)
    base = observations[0]
    for _ in range(300):
        obs = {k: v.copy() for k, v in base.items()}
        n = int(rng.integers(0, 17))
        cars = rng.normal(0.0, [30.0, 4.0, 8.0, 1.0], (16, 4)).astype(np.float32)
        cars[: int(rng.integers(0, 3)), :2] = 0.0  # on the ego's point
        cars[0, 2:4] = obs["ego"][[sf.EGO["vx"], sf.EGO["vy"]]]  # at rest relative to it
        obs["vehicles"][:, :4] = cars
        obs["mask"][:] = (np.arange(16) < n) * (rng.random(16) < 0.9)
        obs["statics"][:] = np.abs(rng.normal(0.0, [20.0, 4.0, 2.0], (2, 3))).astype(np.float32)
        obs["statics_mask"][:] = rng.random(2) < 0.5
        ego = obs["ego"]
        for name, scale in (("lane_offset", 1.5), ("left_marking", 2.0), ("speed", 10.0)):
            ego[sf.EGO[name]] = np.float32(abs(rng.normal(0.0, scale)))
        ego[sf.EGO["goal_direction"]] = rng.choice([-1.0, 0.0, 1.0])
        ego[sf.EGO["left_solid"]], ego[sf.EGO["right_solid"]] = rng.random(2) < 0.5
        observations.append(obs)
    configs = [
        C,
        {**C, "k_l": 1.5, "k_s": 2.0, "k_k1": 0.5, "k_k2": 0.3, "R": 0.7},
        {**C, "k_l": 3.0, "k_s": -1.0, "k_k1": 1.0, "M_dashed": 0.4, "min_distance": 2.5},
    ]
    for config in configs:
        for obs in observations:
            compiled = sf.field_values(obs, config)  # float64, before log(1 + ·)
            oracle = sf.field_values(obs, config, compiled=False)
            assert compiled.dtype == oracle.dtype == np.float64
            assert compiled.tobytes() == oracle.tobytes(), (config, obs)
