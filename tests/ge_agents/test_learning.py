"""Learning checks: fixed seeds, thresholds that a broken agent misses (set from prototype runs:
GE solved every chain run of n = 10, 50, 100; a faithful NoisyNet can stay at s1 forever)."""

import gymnasium as gym
import numpy as np
import pytest

import ge_envs  # noqa: F401
from ge_agents import make_agent
from ge_agents.training import train_lockstep
from tests.ge_agents.helpers import greedy_return

OPTIMAL = 11.0
EVAL_EVERY = 10  # episodes between greedy checks


def episodes_to_optimal_greedy(algorithm, n, seeds, episodes, **config):
    """Train seeds in lockstep; return, per seed, the first training episode after which the
    greedy policy (explore=False) scored the optimal return 11, or None."""
    envs = [gym.make("ChainMDP-v0", n=n) for _ in seeds]
    eval_envs = [gym.make("ChainMDP-v0", n=n) for _ in seeds]
    agent = make_agent(
        algorithm, envs[0].observation_space, envs[0].action_space, config, seed=seeds
    )
    solved_at = {seed: None for seed in seeds}

    def record(episode):
        if episode.phase == "eval" and episode.episode_return >= OPTIMAL - 1e-9:
            if solved_at[episode.seed] is None:
                solved_at[episode.seed] = episode.episode + 1

    train_lockstep(
        agent,
        envs,
        seeds,
        episodes,
        record,
        eval_envs=eval_envs,
        eval_episodes=1,
        episodes_per_iteration=EVAL_EVERY,
        progress=False,
        stop=lambda: all(v is not None for v in solved_at.values()),
    )
    return solved_at


def initial_greedy_reaches_goal(algorithm, n, seed):
    env = gym.make("ChainMDP-v0", n=n)
    agent = make_agent(algorithm, env.observation_space, env.action_space, seed=seed)
    return greedy_return(agent, env) > 1.0


def unlucky_seeds(algorithm, n, count):
    """The first seeds whose untrained greedy policy does not already reach sN.

    With the thermometer encoding a fresh network often prefers "right" everywhere; such lucky
    seeds would solve the chain in episode 1 whatever the algorithm.
    """
    return [s for s in range(100) if not initial_greedy_reaches_goal(algorithm, n, s)][:count]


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
    env = gym.make("CartPole-v1")
    agent = make_agent("dqn", env.observation_space, env.action_space, seed=[0])
    returns, best = [], [0.0]

    def record(episode):
        returns.append(episode.episode_return)
        if len(returns) >= 20:
            best[0] = max(best[0], float(np.mean(returns[-20:])))

    train_lockstep(
        agent,
        [env],
        [0],
        10_000,
        record,
        progress=False,
        stop=lambda: best[0] >= 150 or agent.env_steps >= 50_000,
    )
    assert best[0] >= 150, (best[0], agent.env_steps)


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
