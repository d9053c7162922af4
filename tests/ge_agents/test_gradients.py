"""The training step's hand-derived gradients equal autograd's, on the same draws (float64)."""

import pytest
import torch
from torch.nn import functional as F

import ge_envs  # noqa: F401
from ge_agents.posteriors import (
    NARROW_OUTPUT,
    DiracLinear,
    FactorizedLinear,
    GaussianLinear,
    GroupedLinear,
    IndependentLinear,
    Noise,
    outer_sums,
    softplus,
)
from tests.ge_agents.helpers import SMALL_BATCH, SMALL_CONFIGS, SMALL_SEEDS, small_float64_agent

IN, OUT = 4, 3


class HandDerivedLayer(torch.autograd.Function):
    """A layer's ``SAMPLE`` pass under autograd, with ``sample_backward`` as its backward."""

    @staticmethod
    def forward(ctx, layer, eps, x, *entries):
        names = [*layer.loc_shapes(), *layer.scale_shapes()]
        loc, scale = layer_dicts(layer, entries)
        out, saved = layer.sample_forward(loc, scale, x, eps)
        ctx.layer, ctx.names, ctx.entries, ctx.saved = layer, names, (loc, scale), saved
        return out

    @staticmethod
    def backward(ctx, dout):
        loc, scale = ctx.entries
        grads = (
            {k: torch.zeros_like(v) for k, v in loc.items()},
            {k: torch.zeros_like(v) for k, v in scale.items()},
        )
        dx = ctx.layer.sample_backward(loc, scale, ctx.saved, dout, grads, input_grad=True)
        entry_grads = [{**grads[0], **grads[1]}[name] for name in ctx.names]
        return None, None, dx, *entry_grads


def layer_dicts(layer, entries):
    names = list(layer.loc_shapes())
    loc = dict(zip(names, entries[: len(names)], strict=True))
    scale = dict(zip(layer.scale_shapes(), entries[len(names) :], strict=True))
    return loc, scale


def layer_inputs(layer_class):
    """A layer, its normals and float64 inputs x, locations and (positive) scales."""
    generator = torch.Generator().manual_seed(0)
    layer = layer_class(IN, OUT, SMALL_SEEDS).double()
    noise_shape = layer.noise_shape(SMALL_BATCH)
    eps = torch.randn(SMALL_SEEDS, *noise_shape, generator=generator, dtype=torch.float64)
    x = torch.randn(
        SMALL_SEEDS, SMALL_BATCH, layer.in_features, generator=generator, dtype=torch.float64
    )
    entries = [
        torch.randn(SMALL_SEEDS, *shape, generator=generator, dtype=torch.float64)
        for shape in layer.loc_shapes().values()
    ] + [
        0.1 + torch.rand(SMALL_SEEDS, *shape, generator=generator, dtype=torch.float64)
        for shape in layer.scale_shapes().values()
    ]
    return layer, eps, [t.requires_grad_() for t in (x, *entries)]


class ThreeHeads(GroupedLinear):
    """Bootstrapped DQN's heads' output layer: 3 blocks of (IN, OUT)."""

    def __init__(self, in_features, out_features, num_seeds):
        super().__init__(3 * in_features, 3 * out_features, num_seeds, groups=3)


LAYERS = [DiracLinear, GaussianLinear, IndependentLinear, FactorizedLinear, ThreeHeads]


@pytest.mark.parametrize("layer_class", LAYERS, ids=lambda c: c.__name__)
def test_a_layers_hand_derived_backward_passes_gradcheck(layer_class):
    layer, eps, inputs = layer_inputs(layer_class)
    assert torch.autograd.gradcheck(
        lambda *t: HandDerivedLayer.apply(layer, eps, *t), inputs, eps=1e-6, atol=1e-8
    )


@pytest.mark.parametrize("layer_class", LAYERS, ids=lambda c: c.__name__)
def test_a_layers_hand_derived_backward_equals_autograd_through_its_forward(layer_class):
    layer, eps, (x, *entries) = layer_inputs(layer_class)
    dout = torch.randn(SMALL_SEEDS, SMALL_BATCH, layer.out_features, dtype=torch.float64)
    hand = torch.autograd.grad(
        (HandDerivedLayer.apply(layer, eps, x, *entries) * dout).sum(), [x, *entries]
    )
    loc, scale = layer_dicts(layer, entries)
    reference = torch.autograd.grad(
        (layer(loc, scale, x, Noise.SAMPLE, eps) * dout).sum(), [x, *entries]
    )
    for a, b in zip(hand, reference, strict=True):
        torch.testing.assert_close(a, b, rtol=1e-12, atol=1e-12)


class HandDerivedLoss(torch.autograd.Function):
    """The agent's per-seed loss as a function of phi, with the hand-derived gradient."""

    @staticmethod
    def forward(ctx, phi, agent, batch, noise):
        with torch.no_grad():
            agent.online.phi.copy_(phi)
        loss, gradient = agent.loss_and_gradient(batch, noise)
        ctx.save_for_backward(gradient.clone())
        return loss.clone()

    @staticmethod
    def backward(ctx, grad_loss):
        (gradient,) = ctx.saved_tensors
        return grad_loss[:, None] * gradient, None, None, None


@pytest.mark.parametrize("name", list(SMALL_CONFIGS))
def test_the_hand_derived_loss_and_gradient_equal_autograd_of_the_reference_loss(name):
    agent, batch, noise = small_float64_agent(name)
    reference = agent.loss(batch, noise)
    (reference_gradient,) = torch.autograd.grad(reference.sum(), agent.online.phi)
    loss, gradient = agent.loss_and_gradient(batch, noise)
    torch.testing.assert_close(loss, reference.detach(), rtol=1e-12, atol=1e-12)
    torch.testing.assert_close(gradient, reference_gradient, rtol=1e-10, atol=1e-12)
    assert gradient.abs().sum() > 0


@pytest.mark.parametrize("name", list(SMALL_CONFIGS))
def test_the_hand_derived_gradient_of_the_whole_loss_passes_gradcheck(name):
    agent, batch, noise = small_float64_agent(name)
    phi = agent.online.phi.detach().clone().requires_grad_()
    assert torch.autograd.gradcheck(
        lambda p: HandDerivedLoss.apply(p, agent, batch, noise), [phi], eps=1e-6, atol=1e-7
    )


@pytest.mark.parametrize("target_action", ["sampled", "mean"])
def test_ge_targets_value_a_prime_under_theta_j_greedy_on_the_sample_or_the_mean(target_action):
    agent, batch, noise = small_float64_agent("ge-mean-target-action")
    agent.config = agent.config.replace(target_action=target_action)
    params = agent.target.params()
    sampled = agent.target.q(params, batch["next_obs"], Noise.SAMPLE, None, noise.target)
    mean = agent.target.q(params, batch["next_obs"], Noise.MEAN, None)
    chooser = mean if target_action == "mean" else sampled
    next_q = sampled.gather(-1, chooser.argmax(-1, keepdim=True))[..., 0]
    next_q = next_q + noise.returns * agent.returns.sigmas  # the sigma eps sample of Z
    bootstrap = agent.config.gamma * (1 - batch["terminated"])[..., None]
    expected = batch["reward"][..., None] + bootstrap * next_q
    torch.testing.assert_close(agent._td_target(batch, noise), expected)
    assert (sampled.argmax(-1) != mean.argmax(-1)).any()  # the rules differ in this minibatch


def test_ge_categoricals_mean_target_action_projects_the_mean_greedy_actions_law():
    agent, batch, noise = small_float64_agent("ge-categorical-mean-target-action")
    params, returns, atoms = agent.target.params(), agent.returns, agent.returns.num_atoms
    sampled = agent.target.q(params, batch["next_obs"], Noise.SAMPLE, None, noise.target)
    mean = agent.target.q(params, batch["next_obs"], Noise.MEAN, None)
    best = returns.values(mean).argmax(-1)  # (S, B, K)
    logits = sampled.unflatten(-1, (-1, atoms))  # (S, B, K, A, M)
    chosen = logits.gather(-2, best[..., None, None].expand(*best.shape, 1, atoms))[..., 0, :]
    expected = returns.td_target(batch["reward"], batch["terminated"], 0.99, chosen, None)
    torch.testing.assert_close(agent._td_target(batch, noise), expected)
    assert (returns.values(sampled).argmax(-1) != best).any()


def test_the_sigmas_used_for_acting_follow_phi_after_every_update():
    # Fused Adam does not bump phi's version counter; the cache of sigmas must still refresh.
    agent, _, _ = small_float64_agent("ge-flat-prior", float64=False)
    for _ in range(3):
        before = agent.online.cached_params()[2].clone()
        agent.update()
        sigmas = agent.online.cached_params()[2]
        assert not torch.equal(sigmas, before)
        torch.testing.assert_close(sigmas, agent.online.params()[2].detach(), rtol=2e-7, atol=0)


def test_the_in_place_softplus_is_torchs_up_to_rounding_and_rho_itself_above_20():
    rho = torch.linspace(-30, 100, 10_001)
    out = torch.empty_like(rho)
    torch.testing.assert_close(softplus(rho, out=out), F.softplus(rho), rtol=2e-7, atol=0)
    assert torch.equal(out[rho > 20], rho[rho > 20])


@pytest.mark.parametrize("shape", [(100, 2), (100, 3), (6, 2), (100, 20), (2, 100)])
def test_a_weight_gradient_is_x_transpose_dout_whichever_way_it_is_multiplied(shape):
    n_in, n_out = shape
    generator = torch.Generator().manual_seed(0)
    x, dout = (torch.randn(3, 64, n, generator=generator) for n in shape)
    sums, direct = outer_sums(x, dout), torch.bmm(x.transpose(1, 2), dout)
    narrow = n_out <= NARROW_OUTPUT < n_in
    assert sums.is_contiguous() != narrow  # a narrow one is (dout^T x)^T, a transposed view
    if shape in ((100, 2), (100, 3)):  # the default networks' output layers: the same bits
        assert torch.equal(sums, direct)
    torch.testing.assert_close(sums, direct, rtol=1e-6, atol=1e-5)
