"""The shared learning helpers: target updates and a critic frozen under a policy loss."""

import copy

import torch

from rampbench.agents.common import frozen, mlp, soft_update


def test_soft_update_is_the_per_parameter_polyak_step_to_the_bit():
    torch.manual_seed(0)
    source, target = mlp([5, 8, 2]), mlp([5, 8, 2])
    expected = copy.deepcopy(target)
    with torch.no_grad():
        for t, s in zip(expected.parameters(), source.parameters(), strict=True):
            t.mul_(1.0 - 0.005).add_(s, alpha=0.005)
    soft_update(target, source, 0.005)
    for got, want in zip(target.parameters(), expected.parameters(), strict=True):
        assert torch.equal(got, want)


def test_a_frozen_critic_passes_the_policy_gradient_and_takes_none_itself():
    torch.manual_seed(1)
    actor, critic = mlp([4, 8, 1]), mlp([5, 8, 1])
    s = torch.randn(16, 4)

    def policy_loss():
        return -critic(torch.cat([s, actor(s)], 1)).mean()

    policy_loss().backward()
    expected = [p.grad.clone() for p in actor.parameters()]
    actor.zero_grad()
    critic.zero_grad()
    with frozen(critic):
        loss = policy_loss()
    loss.backward()
    for p, want in zip(actor.parameters(), expected, strict=True):
        assert torch.equal(p.grad, want)
    assert all(p.grad is None for p in critic.parameters())
    assert all(p.requires_grad for p in critic.parameters())  # thawed afterwards


def test_frozen_thaws_after_an_error_and_leaves_frozen_parameters_frozen():
    critic = mlp([3, 4, 1])
    fixed = next(critic.parameters())
    fixed.requires_grad_(False)
    try:
        with frozen(critic):
            raise RuntimeError("inside")
    except RuntimeError:
        pass
    assert [p.requires_grad for p in critic.parameters()] == [False, True, True, True]
