"""Losses are pure functions; checked on hand-made tensors against the papers' formulas."""

import math

import pytest
import torch

from ge_agents.posteriors import DiracLinear, GaussianLinear, Noise
from ge_agents.returns import GaussianReturn, PointReturn, squared_td_loss


def softplus(x):
    return math.log1p(math.exp(x))


def two_parameter_layer(mu_w, mu_b, rho_w, rho_b):
    """A 1 -> 1 Gaussian layer: the two parameters theta = (w, b) of Q(x) = w x + b."""
    loc = {"weight_mu": torch.full((1, 1, 1), mu_w), "bias_mu": torch.full((1, 1, 1), mu_b)}
    sigmas = torch.tensor([[softplus(rho_w), softplus(rho_b)]])  # all of a seed's sigmas, (S, R)
    scale = {
        "weight_sigma": sigmas[:, :1].view(1, 1, 1),
        "bias_sigma": sigmas[:, 1:].view(1, 1, 1),
    }
    return GaussianLinear(1, 1, num_seeds=1), loc, scale, sigmas


def test_ge_loss_equals_the_hand_computed_formula_for_two_parameters():
    mu_w, mu_b, rho_w, rho_b, sigma = 0.5, -0.2, -1.0, -2.0, 0.3
    layer, _, _, sigmas = two_parameter_layer(mu_w, mu_b, rho_w, rho_b)
    # Two minibatch elements with their own theta_j = mu + softplus(rho) * eps_j (by hand).
    x, targets = [1.0, -2.0], [0.7, 0.1]
    eps_w, eps_b = [0.3, -1.1], [0.8, 0.4]
    thetas = [
        (mu_w + softplus(rho_w) * ew, mu_b + softplus(rho_b) * eb)
        for ew, eb in zip(eps_w, eps_b, strict=True)
    ]
    q_hand = [w * xj + b for (w, b), xj in zip(thetas, x, strict=True)]
    entropy_hand = sum(
        math.log(softplus(r)) + 0.5 * math.log(2 * math.pi * math.e) for r in (rho_w, rho_b)
    )
    replay_size = 1000
    expected = (
        sum((q - t) ** 2 for q, t in zip(q_hand, targets, strict=True)) / 2 / (2 * sigma**2)
        - entropy_hand / replay_size
    )
    q = torch.tensor(q_hand).reshape(1, 2, 1)
    loss = GaussianReturn(sigma).loss(
        q,
        torch.tensor(targets).reshape(1, 2, 1),
        torch.ones(1, 2, 1),
        layer.entropy(sigmas),
        1 / replay_size,
    )
    assert loss.shape == (1,)
    assert loss.item() == pytest.approx(expected, rel=1e-6)
    assert layer.entropy(sigmas).item() == pytest.approx(entropy_hand, rel=1e-6)


def test_held_theta_of_the_layer_is_mu_plus_softplus_rho_times_eps():
    layer, loc, scale, _ = two_parameter_layer(0.5, -0.2, -1.0, -2.0)
    layer.weight_eps.fill_(0.3)
    layer.bias_eps.fill_(0.8)
    q = layer(loc, scale, torch.tensor([[[2.0]]]), Noise.HELD, None)
    expected = (0.5 + softplus(-1.0) * 0.3) * 2.0 + (-0.2 + softplus(-2.0) * 0.8)
    assert q.item() == pytest.approx(expected, rel=1e-6)
    assert layer(loc, scale, torch.tensor([[[2.0]]]), Noise.MEAN, None).item() == pytest.approx(
        0.8
    )


def test_local_reparameterization_samples_have_the_layer_mean_and_variance():
    layer, loc, scale, _ = two_parameter_layer(0.5, -0.2, 0.0, -1.0)
    x = torch.full((1, 200_000, 1), 2.0)
    eps = torch.randn((1, 200_000, 1), generator=torch.Generator().manual_seed(1))
    q = layer(loc, scale, x, Noise.SAMPLE, eps).flatten()
    assert q.mean().item() == pytest.approx(0.8, abs=0.01)
    assert q.var().item() == pytest.approx(4 * softplus(0.0) ** 2 + softplus(-1.0) ** 2, rel=0.02)


def test_ge_loss_without_entropy_and_sigma_scaled_out_is_noisynets_loss():
    q, target = torch.randn(3, 5, 1), torch.randn(3, 5, 1)
    mask, sigma = torch.ones(3, 5, 1), 0.25
    ge = GaussianReturn(sigma).loss(q, target, mask, torch.randn(3), entropy_scale=0.0)
    noisynet = PointReturn().loss(q, target, mask, torch.randn(3), entropy_scale=0.5)
    torch.testing.assert_close(ge * 2 * sigma**2, noisynet)
    torch.testing.assert_close(noisynet, ((q - target) ** 2).mean(dim=(1, 2)))


def test_ge_loss_with_a_dirac_posterior_is_dqns_loss():
    dirac = DiracLinear(1, 1, num_seeds=3)
    q, target, mask = torch.randn(3, 5, 1), torch.randn(3, 5, 1), torch.ones(3, 5, 1)
    sigma = 1 / math.sqrt(2)  # 2 sigma^2 = 1
    neg_kl = dirac.entropy(torch.zeros(3, 0))
    ge = GaussianReturn(sigma).loss(q, target, mask, neg_kl, entropy_scale=1e-3)
    torch.testing.assert_close(ge, squared_td_loss(q, target, mask))


def test_masked_heads_only_count_where_the_mask_is_one():
    q = torch.tensor([[[1.0, 5.0], [3.0, 0.0]]])  # (S=1, B=2, K=2)
    target = torch.zeros(1, 2, 2)
    mask = torch.tensor([[[1.0, 0.0], [1.0, 1.0]]])
    assert squared_td_loss(q, target, mask).item() == pytest.approx((1 + 9 + 0) / 3)


def test_gaussian_return_targets_carry_sigma_eps_noise_and_can_drop_it():
    eps = torch.randn((1, 10_000, 1), generator=torch.Generator().manual_seed(3))
    zeros, next_out = torch.zeros(1, 10_000), torch.zeros(1, 10_000, 1, 2)
    noise = GaussianReturn(0.5).td_target(zeros, zeros, 1.0, next_out, eps)  # r + sigma eps
    assert noise.std().item() == pytest.approx(0.5, rel=0.03)
    # the learner draws the targets' eps only for a noisy return (``Learner._step_noise``)
    assert not GaussianReturn(0.5, noisy_targets=False).noisy and not PointReturn().noisy
    assert torch.equal(
        GaussianReturn(0.5).td_target(zeros, zeros, 1.0, next_out, None), zeros[..., None]
    )
