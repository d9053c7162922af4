"""Small shared pieces of the agent tests."""

import gymnasium as gym
import numpy as np

import ge_envs  # noqa: F401
from ge_agents import ALGORITHMS, make_agent


def task_env(algorithm, n=10):
    """A small task the algorithm can act in: the chain, or InvertedPendulum for the ddpg family."""
    if ALGORITHMS[algorithm].actor_critic:
        return gym.make("InvertedPendulum-v5")
    return gym.make("ChainMDP-v0", n=n)


def task_agent(algorithm, seed=0, **config):
    """An unbatched agent of ``algorithm`` and its ``task_env``."""
    env = task_env(algorithm)
    return make_agent(
        algorithm, env.observation_space, env.action_space, config or None, seed=seed
    ), env


def chain_agent(algorithm, n=10, seed=0, **config):
    env = gym.make("ChainMDP-v0", n=n)
    return make_agent(
        algorithm, env.observation_space, env.action_space, config or None, seed=seed
    ), env


def greedy_return(agent, env, seed=0):
    obs, _ = env.reset(seed=seed)
    total, done = 0.0, False
    while not done:
        obs, reward, terminated, truncated, _ = env.step(agent.act(obs, explore=False))
        total, done = total + reward, terminated or truncated
    return total


def run_steps(agent, env, steps, seed=0):
    """Train an unbatched agent for ``steps`` env steps; return the actions it took."""
    obs, _ = env.reset(seed=seed)
    actions = []
    for _ in range(steps):
        action = agent.act(obs)
        next_obs, reward, terminated, truncated, _ = env.step(action)
        agent.observe(obs, action, reward, next_obs, terminated, truncated)
        agent.update()
        actions.append(action)
        obs = env.reset()[0] if terminated or truncated else next_obs
    return np.array(actions)
