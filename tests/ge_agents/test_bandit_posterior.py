"""Section 5.1: with one parameter per arm, GE's q is the exact conjugate posterior."""

import gymnasium as gym
import numpy as np
import pytest

import ge_envs  # noqa: F401
from ge_agents import make_agent
from ge_agents.config import softplus_inverse

SIGMA, PULLS = 1.0, [50, 100, 200, 400]


@pytest.mark.slow
@pytest.mark.parametrize("prior_scale", [None, 0.3])
def test_fitting_ge_on_bandit_data_gives_the_conjugate_posterior(prior_scale):
    """The flat prior gives N(sample mean, sigma^2 / n); a Gaussian prior N(0, s^2) (s =
    prior_scale, the bandit's observation has one entry) gives the conjugate Gaussian posterior
    with precision n / sigma^2 + 1 / s^2."""
    env = gym.make("GaussianBandit-v0", k=len(PULLS), sigma=SIGMA)
    obs, _ = env.reset(seed=0)
    # hidden_sizes=() and the bandit's zero observation: Q(a) = b_a, one parameter per arm.
    config = {
        "hidden_sizes": (),
        "sigma": SIGMA,
        "learning_rate": 1e-2,
        "batch_size": 3000,
        "learning_starts": 0,
        "prior_scale": prior_scale,
    }
    agent = make_agent("ge", env.observation_space, env.action_space, config, seed=0)
    rewards = {arm: [] for arm in range(len(PULLS))}
    for arm, pulls in enumerate(PULLS):
        for _ in range(pulls):
            _, reward, terminated, _, _ = env.step(arm)
            agent.observe(obs, arm, reward, obs, terminated, False)
            rewards[arm].append(reward)
            env.reset()
    for step in range(5000):
        if step == 2000:  # anneal, so minibatch noise does not blur the optimum
            agent.optimizer.param_groups[0]["lr"] = 1e-3
        agent.update()
    locs, scales = agent.online.params()[:2]
    means = locs[0]["bias_mu"].detach().flatten().numpy()
    stds = scales[0]["bias_sigma"].detach().flatten().numpy()
    prior_precision = 0.0 if prior_scale is None else 1 / prior_scale**2
    for arm, pulls in enumerate(PULLS):
        precision = pulls / SIGMA**2 + prior_precision
        posterior_std = precision**-0.5
        posterior_mean = np.sum(rewards[arm]) / SIGMA**2 / precision
        assert stds[arm] == pytest.approx(posterior_std, rel=0.05)
        assert abs(means[arm] - posterior_mean) < 0.05 * posterior_std


def test_ge_on_the_bandit_is_thompson_sampling_with_lower_regret_than_uniform():
    env = gym.make("GaussianBandit-v0", means=[0.0, 0.5, 1.0], sigma=1.0)
    # Thompson sampling starts from the prior: q starts as wide as the N(0, 1) arm means.
    config = {
        "hidden_sizes": (),
        "sigma": 1.0,
        "learning_rate": 1e-2,
        "learning_starts": 10,
        "rho": softplus_inverse(1.0),
    }
    agent = make_agent("ge", env.observation_space, env.action_space, config, seed=0)
    obs, _ = env.reset(seed=0)
    regret = 0.0
    for _ in range(1500):
        arm = agent.act(obs)
        _, reward, terminated, truncated, info = env.step(arm)
        agent.observe(obs, arm, reward, obs, terminated, truncated)
        agent.update()
        regret += info["regret"]
        obs, _ = env.reset()
    uniform_regret = 1500 * np.mean([1.0, 0.5, 0.0])
    assert regret < 0.25 * uniform_regret
