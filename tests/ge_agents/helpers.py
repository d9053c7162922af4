"""Shared pieces of the agent tests: small agents, step loops and the learning checks' harness."""

import contextlib
from dataclasses import dataclass, field

import gymnasium as gym
import numpy as np
import torch

import ge_envs
from ge_agents import ALGORITHMS, make_agent
from ge_agents.training import Episode, train_lockstep
from ge_envs.chain_mdp import RIGHT_END_REWARD, STEPS_IN_GOAL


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


# ---- a small float64 agent for the gradient checks ---------------------------------------------

SMALL_SEEDS, SMALL_BATCH = 2, 5
SMALL_CONFIGS = {
    "dqn": ("dqn", {}),
    "bdqn": ("bdqn", {}),
    "bdqn-linear-heads": ("bdqn", {"head_hidden_layer": False}),
    "noisynet-independent": ("noisynet", {"noise": "independent"}),
    "noisynet-factorized": ("noisynet", {"noise": "factorized"}),
    "noisynet-ge": ("noisynet", {"noise": "ge"}),
    "ge-flat-prior": ("ge", {"prior_scale": None}),
    "ge-gaussian-prior": ("ge", {"prior_scale": 1.0}),
    "ge-no-target-noise": ("ge", {"prior_scale": None, "target_noise": False}),
    "ge-mean-target-action": ("ge", {"target_action": "mean"}),
    "c51": ("c51", {"num_atoms": 7, "v_min": -1.0, "v_max": 2.0}),
    "ge-categorical": ("ge-categorical", {"num_atoms": 7, "v_min": -1.0, "v_max": 2.0}),
    "ge-categorical-mean-target-action": (
        "ge-categorical",
        {"num_atoms": 7, "v_min": -1.0, "v_max": 2.0, "target_action": "mean"},
    ),
}
"""Name -> (algorithm, config) of the agents whose hand-derived gradients are checked."""


def small_float64_agent(name, float64=True):
    """A 2-seed agent of a small network in float64, a minibatch and one step's normals."""
    algorithm, config = SMALL_CONFIGS[name]
    env = gym.make("ChainMDP-v0", n=4)
    config = {
        "hidden_sizes": (5, 6),  # 6 -> 2 actions: an output layer of narrow gradients (outer_sums)
        "batch_size": SMALL_BATCH,
        "learning_starts": 1,
        "entropy_scale": 0.5,  # large, so that the KL term's gradient counts in the check
        "rho": -1.0,
        **config,
    }
    agent = make_agent(
        algorithm, env.observation_space, env.action_space, config, seed=list(range(SMALL_SEEDS))
    )
    if float64:
        agent.online.double()
        agent.target.double()
    rng = np.random.default_rng(0)
    for _ in range(30):
        obs = rng.random((SMALL_SEEDS, 4))
        agent.observe(
            obs,
            rng.integers(0, 2, SMALL_SEEDS),
            rng.random(SMALL_SEEDS),
            rng.random((SMALL_SEEDS, 4)),
            rng.random(SMALL_SEEDS) < 0.2,
            np.zeros(SMALL_SEEDS, bool),
        )
    sample = agent.buffer.sample(SMALL_BATCH, agent.rngs)
    batch = {
        k: torch.from_numpy(v).double() if v.dtype == np.float32 else torch.from_numpy(v)
        for k, v in sample.items()
    }
    return agent, batch, agent._step_noise(SMALL_BATCH)


# ---- the learning checks' harness -------------------------------------------------------------


@dataclass
class SeedRun:
    """One seed's finished episodes, in order: its training episodes and its greedy ones."""

    train: list[Episode] = field(default_factory=list)
    greedy: list[Episode] = field(default_factory=list)


def denormals_flushed() -> bool:
    """Whether this thread flushes denormal floats to zero (torch has no getter)."""
    return bool(torch.tensor([1e-39]) * torch.tensor([1.0]) == 0)  # 1e-39: a float32 denormal


@contextlib.contextmanager
def pinned_torch(flush_denormals: bool):
    """One torch thread and denormals flushed to zero or not inside the block, then as before.

    One thread makes a seed's run the same alone or in a lockstep batch, bit for bit. ge-train
    and ge-eval's runs flush denormals (Adam's moments of unused weights decay into them); a
    learning check pins the setting its measured numbers had.
    """
    threads, flushed = torch.get_num_threads(), denormals_flushed()
    torch.set_num_threads(1)
    torch.set_flush_denormal(flush_denormals)
    try:
        yield
    finally:
        torch.set_flush_denormal(flushed)
        torch.set_num_threads(threads)


def train_seeds(
    algorithm,
    env_id,
    seeds,
    episodes,
    config=None,
    *,
    env_kwargs=None,
    eval_every=None,
    stop=None,
    flush_denormals=False,
):
    """Train ``seeds`` of ``algorithm`` in lockstep, each on its own ``gym.make(env_id)``.

    One batched network in this process (a seed's run is the same alone or in a batch, bit for
    bit with one torch thread), ``episodes`` training episodes per seed at ``config`` (None: the
    algorithm's defaults). ``eval_every``: one greedy episode after every that many training
    episodes, on an env of its own. ``stop(agent, runs)``, checked after every lockstep step,
    ends training early. Training runs on one torch thread, flushing denormals if
    ``flush_denormals`` (``pinned_torch``).

    Returns:
        {seed: SeedRun}, in the order of ``seeds``.
    """
    runs = {seed: SeedRun() for seed in seeds}

    def record(episode):
        run = runs[episode.seed]
        (run.greedy if episode.phase == "eval" else run.train).append(episode)

    with pinned_torch(flush_denormals):
        envs = [gym.make(env_id, **(env_kwargs or {})) for _ in seeds]
        agent = make_agent(
            algorithm, envs[0].observation_space, envs[0].action_space, config, seeds
        )
        greedy = {}
        if eval_every:
            greedy = {
                "eval_envs": [gym.make(env_id, **(env_kwargs or {})) for _ in seeds],
                "eval_episodes": 1,
                "episodes_per_iteration": eval_every,
            }
        train_lockstep(
            agent,
            envs,
            seeds,
            episodes,
            record,
            progress=False,
            stop=None if stop is None else lambda: stop(agent, runs),
            **greedy,
        )
    return runs


# ---- the chain's learning checks --------------------------------------------------------------

OPTIMAL = STEPS_IN_GOAL * RIGHT_END_REWARD  # the chain's optimal return, 11
EVAL_EVERY = 10  # training episodes between greedy checks


def first_optimal_episode(run):
    """The training episode count after which a greedy episode scored ``OPTIMAL``, or None."""
    solved = (e.episode + 1 for e in run.greedy if e.episode_return >= OPTIMAL - 1e-9)
    return next(solved, None)


def episodes_to_optimal_greedy(algorithm, n, seeds, episodes, **config):
    """Train seeds in lockstep on the n-state chain; return, per seed, the first training
    episode after which the greedy policy (explore=False) scored the optimal return 11, or None.
    Training stops once every seed has."""
    runs = train_seeds(
        algorithm,
        "ChainMDP-v0",
        seeds,
        episodes,
        config,
        env_kwargs={"n": n},
        eval_every=EVAL_EVERY,
        stop=lambda agent, runs: all(first_optimal_episode(r) is not None for r in runs.values()),
    )
    return {seed: first_optimal_episode(run) for seed, run in runs.items()}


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


# ---- the sparse tasks' learning checks --------------------------------------------------------

SPARSE_SEEDS, SPARSE_WINDOW = [0, 1], 20


def final_sparse_metrics(env_id, episodes):
    """GE's mean paper metric per seed over its last 20 of ``episodes`` training episodes.

    GE at its defaults, seeds 0 and 1 in lockstep, denormals flushed as ge-train and ge-eval
    flush them.
    """
    runs = train_seeds("ge", env_id, SPARSE_SEEDS, episodes, flush_denormals=True)
    finals = []
    for run in runs.values():
        last = run.train[-SPARSE_WINDOW:]
        metric = [
            ge_envs.paper_metric(env_id, e.episode_return, e.length, e.terminated) for e in last
        ]
        finals.append(float(np.mean(metric)))
    return finals
