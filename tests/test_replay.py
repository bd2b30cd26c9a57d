"""Prioritized replay: sampling frequencies, importance weights, eqs. 5-6."""

import numpy as np
from scipy.stats import chisquare

from rampbench.agents.replay import ReplayBuffer, SumTree


def _buffer(n=8, prioritized=True, capacity=8):
    buf = ReplayBuffer(capacity, {"x": ((), "int64")}, prioritized=prioritized, alpha=1.0,
                       epsilon=0.0, seed=0)  # fmt: skip
    for i in range(n):
        buf.add(x=i)
    return buf


def test_sum_tree_vectorized_update_and_find():
    for capacity in (5, 100, 70_000):
        tree = SumTree(capacity)
        assert tree.size >= capacity
        tree.update(np.arange(5), np.array([1.0, 2.0, 3.0, 4.0, 0.0]))
        assert tree.total == 10.0
        found = tree.find(np.array([0.5, 1.5, 3.5, 9.9]))
        np.testing.assert_array_equal(found, [0, 1, 2, 3])
        tree.update(np.array([3, 3]), np.array([0.0, 2.0]))  # duplicates: last wins
        assert tree.total == 8.0


def test_find_matches_a_linear_scan():
    rng = np.random.default_rng(1)
    tree = SumTree(1000)
    p = rng.random(1000)
    tree.update(np.arange(1000), p)
    mass = rng.random(500) * tree.total
    expected = np.searchsorted(np.cumsum(p), mass, side="left")
    np.testing.assert_array_equal(tree.find(mass), expected)


def test_sampling_frequencies_match_priorities():
    buf = _buffer()
    priorities = np.arange(1, 9, dtype=float)
    buf.update_priorities(np.arange(8), priorities)
    counts = np.zeros(8)
    for _ in range(2000):
        index, _, _ = buf.sample(16)
        np.add.at(counts, index, 1)
    expected = priorities / priorities.sum() * counts.sum()
    assert chisquare(counts, expected).pvalue > 0.01


def test_importance_weights():
    buf = _buffer()
    buf.update_priorities(np.arange(8), np.array([1, 1, 1, 1, 1, 1, 1, 9.0]))
    index, weights, batch = buf.sample(64, beta=1.0)
    p = np.where(batch["x"] == 7, 9 / 16, 1 / 16)
    w = (8 * p) ** -1.0
    np.testing.assert_allclose(weights, w / w.max())
    assert weights.max() == 1.0


def test_new_samples_get_max_priority_and_uniform_mode():
    buf = _buffer(n=4)
    buf.update_priorities(np.arange(4), np.array([1.0, 5.0, 2.0, 1.0]))
    buf.add(x=99)
    assert buf.tree.leaves(np.array([4]))[0] == 5.0
    uniform = _buffer(prioritized=False)
    _, weights, _ = uniform.sample(32)
    assert np.all(weights == 1.0)


def test_combined_td_eqs_5_6():
    # Δ_u = |3 - 1| = 2, Δ_l = |1 - 0| = 1 -> λ = 2/3 -> δ = 2/3*3 + 1/3*1 = 7/3
    out = ReplayBuffer.combined_td(np.array([3.0]), np.array([-1.0]), np.array([1.0]),
                                   np.array([0.0]))  # fmt: skip
    np.testing.assert_allclose(out, [7.0 / 3.0])
    # 0/0: no change on either level -> λ = 0.5
    out = ReplayBuffer.combined_td(np.array([2.0]), np.array([4.0]), np.array([2.0]),
                                   np.array([4.0]))  # fmt: skip
    np.testing.assert_allclose(out, [3.0])
    buf = _buffer()
    buf.update_td(np.array([0]), np.array([3.0]), np.array([1.0]))  # first time: from 0
    np.testing.assert_allclose(buf.prev_td[0], [3.0, 1.0])
    assert buf.tree.leaves(np.array([0]))[0] == np.float64(0.75 * 3 + 0.25 * 1)


def test_state_round_trip_continues_identically():
    a = _buffer()
    a.update_priorities(np.arange(8), np.arange(1, 9, dtype=float))
    b = _buffer()
    b.restore(a.state())
    ia, wa, _ = a.sample(16)
    ib, wb, _ = b.sample(16)
    np.testing.assert_array_equal(ia, ib)
    np.testing.assert_array_equal(wa, wb)


def test_checkpoint_state_is_a_tensor_snapshot_and_numpy_states_still_restore(tmp_path):
    """The state's arrays are tensors (torch.save writes them without pickling), copied
    from the buffer; a state saved before that (numpy arrays) restores the same."""
    import torch

    a = _buffer()
    a.update_td(np.arange(8), np.arange(8, dtype=float), np.arange(8, 0, -1, dtype=float))
    state = a.state()
    assert all(isinstance(v, torch.Tensor) for v in state["data"].values())
    assert isinstance(state["prev_td"], torch.Tensor) and isinstance(state["tree"], torch.Tensor)
    torch.save(state, tmp_path / "replay.pt")
    a.data["x"][:] = -1  # the state is a copy, not a view of the live arrays
    assert state["data"]["x"].tolist() == list(range(8))
    as_numpy = {**state, "data": {k: v.numpy() for k, v in state["data"].items()},
                "prev_td": state["prev_td"].numpy(), "tree": state["tree"].numpy()}  # fmt: skip
    for saved in (torch.load(tmp_path / "replay.pt", weights_only=False), as_numpy):
        b = _buffer(n=0)
        b.restore(saved)
        assert b.data["x"].tolist() == list(range(8))
        np.testing.assert_array_equal(b.prev_td, a.prev_td)
        np.testing.assert_array_equal(b.tree.leaf, a.tree.leaf)
        assert (b.pos, b.size, b.max_priority) == (a.pos, a.size, a.max_priority)
        ia, wa, _ = _buffer_like(a, state).sample(16)
        ib, wb, _ = b.sample(16)
        np.testing.assert_array_equal(ia, ib)
        np.testing.assert_array_equal(wa, wb)


def _buffer_like(buf, state):
    """A fresh buffer restored from ``state`` (``buf``'s arrays were overwritten)."""
    fresh = _buffer(n=0, prioritized=buf.prioritized, capacity=buf.capacity)
    fresh.restore(state)
    return fresh


def test_a_copied_buffer_samples_as_the_original():
    """A deep copy (or a pickle) of a prioritized buffer keeps its sum tree whole: its
    block sums follow its own leaves, and it samples what the original samples."""
    import copy
    import pickle

    for duplicate in (copy.deepcopy, lambda b: pickle.loads(pickle.dumps(b))):
        buf = _buffer(n=8, capacity=70)
        other = duplicate(buf)
        for b in (buf, other):
            b.update_priorities(np.array([1, 2, 3]), np.array([5.0, 0.0, 9.0]))
        assert other.tree.total == buf.tree.total == float(other.tree.leaf.sum())
        index, weights, _ = other.sample(16, 0.4)
        again, same_weights, _ = buf.sample(16, 0.4)
        np.testing.assert_array_equal(index, again)
        np.testing.assert_array_equal(weights, same_weights)
