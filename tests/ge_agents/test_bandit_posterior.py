"""Section 5.1: with one parameter per arm, GE's q is the exact conjugate posterior."""

import gymnasium as gym
import numpy as np
import pytest

import ge_envs  # noqa: F401
from eval_protocols.bandit import (
    EXAMPLE_MEANS,
    RUNS,
    SETTINGS,
    SIGMA,
    THOMPSON_RUNS_PER_BANDIT,
    bandit_means,
    exact_thompson_regret,
    ge_regret,
)
from ge_agents import make_agent

PULLS = [50, 100, 200, 400]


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


ONE_SMALL_STEP, THREE_LARGE_STEPS = SETTINGS.values()


@pytest.mark.parametrize("fixed_means", [EXAMPLE_MEANS, None], ids=["example-means", "random"])
def test_ge_regret_against_exact_thompson_sampling(fixed_means):
    """GE against exact Thompson sampling with GE's prior N(0, 3^2), over 300 pulls.

    Measured: cumulative regret, mean +- std over runs (GE: seeds 0-99, each on bandit i;
    exact TS: 10 runs on each of the same 100 bandits); arm means [0, 0.5, 1] as in the README's
    example, or drawn from N(0, 1) per bandit by the env:

    | agent                                         | example means | random means |
    |-----------------------------------------------|---------------|--------------|
    | exact Thompson sampling (1000 runs)           | 18.9 +- 13.4  | 16.3 +- 11.3 |
    | GE, 1 step of lr 1e-2 per pull, from pull 10  | 83.8 +- 28.3  | 93.7 +- 50.4 |
    | GE, 3 steps of lr 0.1 per pull, from pull 1   | 22.4 +- 12.7  | 17.2 +- 7.5  |

    One small step per pull lags the posterior: after 300 pulls q's std is 2.99x (2.89x) the
    posterior's, the median over runs and arms, so GE goes on exploring: 4.4x (5.7x) exact TS's
    regret. Three steps of 0.1 keep q's std at 1.01x (1.02x) and the regret at 1.19x (1.06x).
    (Each pull is an episode, so GE's held theta is drawn anew for every pull: Thompson
    sampling either way; these are the default's numbers, within 11% of resample="step"'s:
    79.4, 92.0, 20.2, 17.6.) A
    uniform agent's regret on the example means is 150; an agent that lags as the first does,
    or does not learn, fails the last assert.
    """
    means = bandit_means(RUNS, fixed_means)
    thompson = exact_thompson_regret(np.repeat(means, THOMPSON_RUNS_PER_BANDIT, axis=0))
    slow, slow_widths = ge_regret(*ONE_SMALL_STEP, fixed_means)
    fast, fast_widths = ge_regret(*THREE_LARGE_STEPS, fixed_means)
    assert np.median(slow_widths) > 2.0
    assert abs(np.median(fast_widths) - 1.0) < 0.1
    assert slow.mean() > 3.0 * thompson.mean()
    assert fast.mean() < 1.4 * thompson.mean()
