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


def run_lockstep(algorithm, seeds, steps, config=None, n=10):
    """Train ``seeds`` in lockstep on their own ``task_env``; (actions (steps, S, ...), agent)."""
    envs = [task_env(algorithm, n) for _ in seeds]
    agent = make_agent(algorithm, envs[0].observation_space, envs[0].action_space, config, seeds)
    obs = np.stack([env.reset(seed=s)[0] for env, s in zip(envs, seeds, strict=True)])
    history = []
    for _ in range(steps):
        actions = agent.act(obs)
        results = [env.step(a) for env, a in zip(envs, actions, strict=True)]
        next_obs = np.stack([r[0] for r in results])
        terminated, truncated = (np.array([r[i] for r in results]) for i in (2, 3))
        agent.observe(obs, actions, [r[1] for r in results], next_obs, terminated, truncated)
        agent.update()
        for i in np.flatnonzero(terminated | truncated):
            next_obs[i] = envs[i].reset()[0]
        obs = next_obs
        history.append(np.asarray(actions))
    return np.array(history), agent
