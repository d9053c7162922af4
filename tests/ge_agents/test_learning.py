"""Learning checks: fixed seeds, thresholds that a broken agent misses (set from prototype runs:
GE solved every chain run of n = 10, 50, 100; a faithful NoisyNet can stay at s1 forever)."""

import gymnasium as gym
import numpy as np
import pytest

import ge_envs  # noqa: F401
from ge_agents import make_agent
from tests.ge_agents.helpers import (
    episodes_to_optimal_greedy,
    initial_greedy_reaches_goal,
    train_seeds,
    unlucky_seeds,
)


@pytest.mark.slow
@pytest.mark.parametrize("algorithm", ["dqn", "ge", "bdqn"])
def test_reaches_the_optimal_greedy_return_on_chain_n10_for_3_of_3_seeds(algorithm):
    solved_at = episodes_to_optimal_greedy(algorithm, 10, unlucky_seeds(algorithm, 10, 3), 300)
    assert all(solved_at.values()), solved_at


@pytest.mark.slow
def test_noisynet_reaches_the_optimal_greedy_return_on_chain_n10_for_2_of_3_seeds():
    # A faithful NoisyNet can stay at s1 forever, so one failure is allowed. On these seeds
    # (1, 2, 3 for Fortunato's layer) none failed when this was written: they solved after 60,
    # 50 and 40 episodes (GE's layer, noise="ge", on its unlucky seeds 1, 4, 7: 60, 50, 70).
    solved_at = episodes_to_optimal_greedy("noisynet", 10, unlucky_seeds("noisynet", 10, 3), 300)
    assert sum(v is not None for v in solved_at.values()) >= 2, solved_at


@pytest.mark.slow
def test_ge_reaches_the_optimal_greedy_return_on_chain_n50_from_unlucky_starts():
    solved_at = episodes_to_optimal_greedy("ge", 50, unlucky_seeds("ge", 50, 2), 600)
    assert all(solved_at.values()), solved_at


def test_lucky_seeds_exist_which_is_why_the_learning_tests_skip_them():
    assert initial_greedy_reaches_goal("ge", 10, 0)
    assert unlucky_seeds("ge", 10, 3) == [1, 4, 7]


@pytest.mark.slow
def test_dqn_reaches_windowed_return_150_on_cartpole_within_50000_steps():
    def window_means(returns):  # the mean of each 20 consecutive episodes' returns
        return [float(np.mean(returns[i - 20 : i])) for i in range(20, len(returns) + 1)]

    def stop(agent, runs):  # one seed ends at most one episode a step: the last window decides
        last = [e.episode_return for e in runs[0].train[-20:]]
        return (len(last) == 20 and np.mean(last) >= 150) or agent.env_steps >= 50_000

    (run,) = train_seeds("dqn", "CartPole-v1", [0], 10_000, stop=stop).values()
    best = max([0.0, *window_means([e.episode_return for e in run.train])])
    assert best >= 150, (best, sum(e.length for e in run.train))


@pytest.mark.slow
def test_ge_widens_the_weights_of_states_it_has_not_visited():
    """The README's "why GE escapes": the entropy term, with no data gradient on the
    weights that unvisited states use, grows their sigma steadily (Adam steps of ~lr), up to
    their prior's std (here 0.3 / sqrt(50) = 0.042, the first layer's fan-in being 50)."""
    seed = unlucky_seeds("ge", 50, 1)[0]
    env = gym.make("ChainMDP-v0", n=50)
    agent = make_agent("ge", env.observation_space, env.action_space, seed=seed)
    obs, _ = env.reset(seed=0)
    visited = set()
    for _ in range(2000):
        action = agent.act(obs)
        next_obs, reward, terminated, truncated, info = env.step(action)
        agent.observe(obs, action, reward, next_obs, terminated, truncated)
        agent.update()
        visited.add(info["state"])
        obs = env.reset()[0] if terminated or truncated else next_obs
    unvisited = sorted(set(range(50)) - visited)
    assert len(unvisited) > 10  # still stuck near s1
    scales = agent.online.params()[1]
    sigma = scales[0]["weight_sigma"][0].detach()  # (inputs, hidden): input i is on in states >= i
    prior_std = agent.config.hidden_prior_scale / 50**0.5
    assert sigma[unvisited].mean() > 0.8 * prior_std  # measured: 0.037
    assert sigma[unvisited].mean() > 2 * 0.017  # from 0.017 at the start
    assert sigma[unvisited].mean() > sigma[sorted(visited)].mean()
