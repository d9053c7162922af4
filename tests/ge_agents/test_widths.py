"""GE's weight widths: the Gaussian prior bounds them, the paper's flat prior does not."""

import math

import gymnasium as gym
import numpy as np
import pytest
import torch

from ge_agents import LearnerConfig, make_agent
from tests.ge_agents.helpers import pinned_torch

OBS_SPACE = gym.spaces.Box(-np.inf, np.inf, (4,), np.float32)
ACTION_SPACE = gym.spaces.Discrete(2)
PAPER = {"prior_scale": None, "sigma": 0.1}  # eq. (7) exactly; Adam, as the first author's code


def zero_target_agent(config, seed=0, transitions=2_000):
    """A GE agent whose replay holds N(0, 1) observations with reward 0 and terminated=True,
    so every target is exactly 0: no exploration, no bootstrapping, only the objective."""
    agent = make_agent("ge", OBS_SPACE, ACTION_SPACE, config, seed=seed)
    rng = np.random.default_rng(seed)
    for _ in range(transitions):
        obs = rng.standard_normal(4).astype(np.float32)
        agent.observe(obs, int(rng.integers(2)), 0.0, obs, True, False)
    return agent


def mean_width(agent):
    with torch.no_grad():
        return float(agent.online.params()[2].mean())


UPDATES = 5_000


def width_after_updates(config) -> float:
    """The mean sigma_theta of a zero-target agent after ``UPDATES`` updates (one torch thread,
    denormals kept, as in the fresh processes that measured the numbers below)."""
    with pinned_torch(flush_denormals=False):
        agent = zero_target_agent(config)
        for _ in range(UPDATES):
            agent.update()
        return mean_width(agent)


@pytest.mark.slow
def test_the_default_keeps_mean_sigma_theta_below_0_1_over_5000_updates_where_the_flat_prior_exceeds_0_4():
    # Measured on an AVX2 AMD EPYC: the default 0.0323, the flat prior 0.578 (its second hidden
    # layer dead under the mean theta, the widths feeding it growing at Adam's ~lr per step:
    # 1.28 after 10,000 updates, 3.46 after 20,000, where the default stays at 0.034); one prior
    # of c = 3 for every layer (hidden_prior_scale=None): 0.285 after 20,000. The two configs
    # differ in a shape field (prior_scale), so they train one after the other, not in lockstep.
    widths = {name: width_after_updates(c) for name, c in (("default", None), ("paper", PAPER))}
    assert widths["default"] < 0.1, widths  # the mean of the default's prior stds is 0.041
    assert widths["paper"] > 0.4, widths  # ten times that mean, and still growing


TWO_PRIORS = {"hidden_sizes": (3,), "prior_scale": 2.0, "hidden_prior_scale": 0.5}


def test_neg_kl_is_the_entropy_plus_the_expected_log_gaussian_prior_by_hand():
    agent = make_agent("ge", OBS_SPACE, ACTION_SPACE, TWO_PRIORS)
    params = agent.online.params()
    locs, scales = params[:2]
    expected = 0.0
    for layer, fan_in, c in ((0, 4, 0.5), (1, 3, 2.0)):  # the hidden layer, the output layer
        prior_var = c**2 / fan_in
        for name in ("weight", "bias"):
            mu, sigma = locs[layer][f"{name}_mu"].double(), scales[layer][f"{name}_sigma"].double()
            entropy = (sigma.log() + 0.5 * math.log(2 * math.pi * math.e)).sum()
            expected += float(
                (entropy - ((mu.square() + sigma.square()) / (2 * prior_var)).sum()).detach()
            )
    assert float(agent.online.neg_kl(params)[0].detach()) == pytest.approx(expected, rel=1e-5)


def test_without_data_the_prior_term_is_stationary_where_sigma_equals_the_prior_std():
    agent = make_agent("ge", OBS_SPACE, ACTION_SPACE, TWO_PRIORS)
    # layer 0 (hidden, c = 0.5): 4 x 3 + 3 entries; layer 1 (output, c = 2): 3 x 2 + 2
    prior_stds = torch.tensor([0.5 / 4**0.5] * 15 + [2.0 / 3**0.5] * 8)
    with torch.no_grad():
        L = sum(agent.online.loc_sizes)
        agent.online.phi[0, :L] = 0.0
        agent.online.phi[0, L : L + 23] = torch.log(torch.expm1(prior_stds))
    agent.online.neg_kl(agent.online.params()).sum().backward()
    assert agent.online.phi.grad[0, L : L + 23].abs().max() < 1e-5


def test_the_flat_prior_is_the_paper_entropy_alone():
    agent = make_agent("ge", OBS_SPACE, ACTION_SPACE, PAPER)
    params = agent.online.params()
    sigma = params[2].double()
    entropy = (sigma.log() + 0.5 * math.log(2 * math.pi * math.e)).sum()
    assert float(agent.online.neg_kl(params)[0]) == pytest.approx(float(entropy), rel=1e-6)


def one_update(config):
    agent = zero_target_agent({**config, "learning_starts": 1}, transitions=64)
    before = agent.online.phi.detach().clone()
    agent.update()
    return agent, before, agent.online.phi.detach() - before


def test_sgd_steps_phi_by_minus_the_learning_rate_times_the_gradient():
    agent, _, step = one_update({"optimizer": "sgd", "learning_rate": 0.01})
    # float32 phi near rho = -4 rounds a step to about 2e-7
    torch.testing.assert_close(step, -0.01 * agent.online.phi.grad, rtol=1e-4, atol=5e-7)


def test_scale_learning_rate_scales_only_the_step_of_the_rho_entries():
    _, _, adam = one_update({})
    _, _, slow_rho = one_update({"scale_learning_rate": 1e-4})
    L = sum(zero_target_agent({}, transitions=0).online.loc_sizes)
    torch.testing.assert_close(slow_rho[:, :L], adam[:, :L], rtol=0, atol=0)
    torch.testing.assert_close(slow_rho[:, L:], 0.1 * adam[:, L:], rtol=1e-3, atol=5e-7)


def test_the_hidden_layers_prior_is_hidden_prior_scale_and_none_gives_them_prior_scale():
    fan_ins, widths = (4, 5, 3), (5, 3, 2)

    def layer_precisions(config):  # each layer's (least, largest) prior precision 1 / s^2
        agent = make_agent("ge", OBS_SPACE, ACTION_SPACE, {"hidden_sizes": (5, 3), **config})
        sizes = [(n + 1) * m for n, m in zip(fan_ins, widths, strict=True)]
        blocks = agent.online.prior_precision.split(sizes)
        return [(float(b.min()), float(b.max())) for b in blocks]

    def expected(scales):
        return [pytest.approx((n / c**2, n / c**2)) for n, c in zip(fan_ins, scales, strict=True)]

    assert layer_precisions({}) == expected((0.3, 0.3, 3.0))
    assert layer_precisions({"hidden_prior_scale": None}) == expected((3.0, 3.0, 3.0))
    flat = make_agent("ge", OBS_SPACE, ACTION_SPACE, {"prior_scale": None})
    assert flat.online.prior_precision is None  # the flat prior ignores hidden_prior_scale


def test_the_prior_applies_to_ge_only_and_other_algorithms_ignore_it():
    for algorithm in ("dqn", "noisynet", "bdqn"):
        agent = make_agent(algorithm, OBS_SPACE, ACTION_SPACE, {"prior_scale": 1.0})
        assert agent.online.prior_precision is None
    assert make_agent("ge", OBS_SPACE, ACTION_SPACE).online.prior_precision is not None


@pytest.mark.parametrize(
    "field, value, message",
    [
        ("prior_scale", 0.0, "None or > 0"),
        ("hidden_prior_scale", -1.0, "None or > 0"),
        ("optimizer", "rmsprop", "one of ('adam', 'sgd')"),
        ("scale_learning_rate", -1.0, "None or > 0"),
    ],
)
def test_bad_width_options_name_the_field_and_the_allowed_values(field, value, message):
    with pytest.raises(ValueError, match=field) as error:
        LearnerConfig(**{field: value})
    assert message in str(error.value)
