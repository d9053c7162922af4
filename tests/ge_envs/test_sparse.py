import gymnasium as gym
import numpy as np
import pytest

import ge_envs  # noqa: F401
from ge_envs.sparse import SPARSE_TASKS

EPISODES = 8


def random_episodes(env_id: str, episodes: int = EPISODES, **kwargs):
    """Yield (sparse, base) step tuples of seeded random rollouts of the two tasks in lockstep."""
    sparse = gym.make(env_id, **kwargs)
    base = gym.make(SPARSE_TASKS[env_id].base_id, **kwargs)
    sparse.action_space.seed(0)
    for episode in range(episodes):
        sparse_obs, _ = sparse.reset(seed=episode)
        base_obs, _ = base.reset(seed=episode)
        np.testing.assert_array_equal(sparse_obs, base_obs)
        done = False
        while not done:
            action = sparse.action_space.sample()
            s, b = sparse.step(action), base.step(action)
            yield s, b
            done = s[2] or s[3]


@pytest.mark.parametrize("env_id", list(SPARSE_TASKS))
def test_reward_is_zero_except_on_termination_and_dense_reward_is_the_base_reward(env_id):
    terminal_reward = SPARSE_TASKS[env_id].terminal_reward
    for (obs, reward, terminated, truncated, info), base in random_episodes(env_id):
        np.testing.assert_array_equal(obs, base[0])
        assert (terminated, truncated) == (base[2], base[3])
        assert info["dense_reward"] == base[1]
        assert reward == (terminal_reward if terminated else 0.0)


@pytest.mark.parametrize(
    "env_id, expected_terminal_reward",
    [
        ("SparseCartPole-v0", -1.0),
        ("SparseMountainCar-v0", 1.0),
        ("SparseAcrobot-v0", 1.0),
        ("SparseInvertedPendulum-v0", -1.0),
        ("SparseInvertedDoublePendulum-v0", -1.0),
    ],
)
def test_terminal_reward_sign_of_each_task(env_id, expected_terminal_reward):
    assert SPARSE_TASKS[env_id].terminal_reward == expected_terminal_reward


@pytest.mark.parametrize("env_id", ["SparseCartPole-v0", "SparseInvertedPendulum-v0"])
def test_failure_tasks_pay_minus_one_when_they_terminate(env_id):
    rewards = [s[1] for s, _ in random_episodes(env_id, episodes=3) if s[2]]
    assert rewards == [-1.0, -1.0, -1.0]  # random play drops the pole in every episode


def test_mountaincar_pays_plus_one_when_the_goal_is_reached():
    env = gym.make("SparseMountainCar-v0")
    env.reset(seed=0)
    env.unwrapped.state = np.array([0.55, 0.06])  # just short of the goal, moving right
    _, reward, terminated, truncated, info = env.step(2)
    assert (reward, terminated, truncated) == (1.0, True, False)
    assert info["dense_reward"] == -1.0


@pytest.mark.parametrize("env_id", ["SparseMountainCar-v0", "SparseAcrobot-v0"])
def test_truncation_pays_zero(env_id):
    steps = list(random_episodes(env_id, episodes=1, max_episode_steps=20))
    (_, reward, terminated, truncated, _), _ = steps[-1]
    assert len(steps) == 20
    assert (reward, terminated, truncated) == (0.0, False, True)


@pytest.mark.parametrize("env_id", list(SPARSE_TASKS))
def test_max_episode_steps_and_base_kwargs_pass_through(env_id):
    env = gym.make(env_id, max_episode_steps=7)
    assert env.spec.max_episode_steps == 7
    assert (
        gym.make(env_id).spec.max_episode_steps
        == gym.spec(SPARSE_TASKS[env_id].base_id).max_episode_steps
    )


def test_base_task_kwargs_reach_the_base_task():
    env = gym.make("SparseInvertedPendulum-v0", reset_noise_scale=0.0)
    obs, _ = env.reset(seed=0)
    np.testing.assert_array_equal(obs, np.zeros(4))
    assert gym.make("SparseCartPole-v0", sutton_barto_reward=True).unwrapped._sutton_barto_reward
