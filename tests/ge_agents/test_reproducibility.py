"""Seeds alone decide a run: no global RNG, same seed same run, batch-mates change nothing."""

import numpy as np
import pytest
import torch

import ge_envs  # noqa: F401
from ge_agents import ALGORITHMS, make_agent
from tests.ge_agents.helpers import chain_agent, run_lockstep, run_steps, task_agent, task_env

LOCKSTEP_STEPS = 1100
"""With the default learning_starts of 500: about 600 updates, six hard target syncs (soft updates
every step for the ddpg family), dozens of episodes per seed, and the replay buffer's growth past
its first 1,024 rows, where a batch-mate's leak or a reduction in another order would show."""


@pytest.mark.parametrize("algorithm", list(ALGORITHMS))
def test_a_run_leaves_numpy_and_torch_global_rng_untouched(algorithm):
    np_state, torch_state = np.random.get_state(), torch.get_rng_state()
    agent, env = task_agent(algorithm, learning_starts=20)
    run_steps(agent, env, 100)
    assert np.array_equal(np.random.get_state()[1], np_state[1])
    assert torch.equal(torch.get_rng_state(), torch_state)


@pytest.mark.parametrize("algorithm", list(ALGORITHMS))
def test_same_seed_twice_gives_identical_actions_and_parameters(algorithm):
    runs = []
    for _ in range(2):
        agent, env = task_agent(algorithm, seed=7, learning_starts=50)
        runs.append((run_steps(agent, env, 300), [p.detach() for p in agent.online.parameters()]))
    np.testing.assert_array_equal(runs[0][0], runs[1][0])
    for a, b in zip(runs[0][1], runs[1][1], strict=True):
        assert torch.equal(a, b)


def test_different_seeds_give_different_initial_parameters():
    a, _ = chain_agent("ge", seed=0)
    b, _ = chain_agent("ge", seed=1)
    assert not torch.equal(next(a.online.parameters()), next(b.online.parameters()))


@pytest.mark.slow
@pytest.mark.parametrize("algorithm", list(ALGORITHMS))
def test_seed_alone_and_in_a_lockstep_batch_of_4_give_the_same_run(algorithm):
    alone_actions, alone = run_lockstep(algorithm, [3], LOCKSTEP_STEPS)
    batch_actions, batch = run_lockstep(algorithm, [1, 3, 5, 6], LOCKSTEP_STEPS)
    np.testing.assert_array_equal(alone_actions[:, 0], batch_actions[:, 1])
    for a, b in zip(alone.online.parameters(), batch.online.parameters(), strict=True):
        assert torch.equal(a[0], b[1])  # bit for bit (the issue asks for 1e-4)


VARIANTS = [
    ("noisynet", {"noise": "factorized"}),
    ("noisynet", {"noise": "ge"}),
    ("bdqn", {"head_hidden_layer": False}),
    ("ddpg-noisynet", {"noise": "ge"}),
    ("ge", {"resample": 7, "target_action": "mean"}),
]


@pytest.mark.slow
@pytest.mark.parametrize(
    "algorithm, config",
    VARIANTS,
    ids=[f"{a}-{'-'.join(map(str, c.values()))}" for a, c in VARIANTS],
)
def test_a_config_variant_gives_the_same_run_alone_and_in_a_lockstep_batch_of_4(algorithm, config):
    alone_actions, alone = run_lockstep(algorithm, [3], LOCKSTEP_STEPS, config)
    batch_actions, batch = run_lockstep(algorithm, [1, 3, 5, 6], LOCKSTEP_STEPS, config)
    np.testing.assert_array_equal(alone_actions[:, 0], batch_actions[:, 1])
    assert torch.equal(alone.online.phi[0], batch.online.phi[1])


PER_SEED = [
    ("dqn", {"learning_rate": [1e-3, 3e-4], "epsilon": [0.1, 0.4]}),
    ("ge", {"sigma": [0.01, 0.1], "rho": [-4.0, -2.0]}),
    ("ge", {"entropy_scale": [None, 1e-3], "learning_rate": [1e-3, 1e-4]}),
    ("ge", {"learning_rate": [1e-5, 3e-6], "optimizer": ["sgd", "sgd"]}),  # SGD: 1e-3 diverges
    ("noisynet", {"rho": [-6.0, -3.0], "learning_rate": [5e-4, 1e-3]}),
    ("ddpg-ge", {"sigma": [0.1, 0.01], "learning_rate": [1e-3, 1e-4]}),
]


@pytest.mark.parametrize(
    "algorithm, values", PER_SEED, ids=[f"{a}-{'-'.join(v)}" for a, v in PER_SEED]
)
def test_seeds_with_their_own_data_fields_in_one_batch_train_as_each_alone(algorithm, values):
    steps, seeds = 300, [3, 4]
    configs = [{k: v[i] for k, v in values.items()} | {"learning_starts": 50} for i in range(2)]

    batch_actions, batch = run_lockstep(algorithm, seeds, steps, configs)
    for i, seed in enumerate(seeds):
        alone_actions, alone = run_lockstep(algorithm, [seed], steps, [configs[i]])
        np.testing.assert_array_equal(alone_actions[:, 0], batch_actions[:, i])
        assert torch.equal(alone.online.phi[0], batch.online.phi[i]), seed


def test_seeds_trained_together_may_differ_only_in_data_fields():
    env = task_env("ge")
    with pytest.raises(ValueError, match="config field 'batch_size' differs between seeds"):
        make_agent("ge", env.observation_space, env.action_space, [{}, {"batch_size": 32}], [0, 1])
