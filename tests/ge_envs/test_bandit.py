import gymnasium as gym
import numpy as np
import pytest

import ge_envs  # noqa: F401


def test_seeded_means_are_reproducible_and_kept_across_unseeded_resets():
    env = gym.make("GaussianBandit-v0", k=5)
    env.reset(seed=7)
    means = env.unwrapped.means.copy()
    env.reset()
    np.testing.assert_array_equal(env.unwrapped.means, means)
    other = gym.make("GaussianBandit-v0", k=5)
    other.reset(seed=7)
    np.testing.assert_array_equal(other.unwrapped.means, means)
    other.reset(seed=8)
    assert not np.array_equal(other.unwrapped.means, means)


def test_given_means_are_used_and_fixed():
    env = gym.make("GaussianBandit-v0", means=[0.5, -1.0, 2.0])
    env.reset(seed=1)
    np.testing.assert_array_equal(env.unwrapped.means, [0.5, -1.0, 2.0])
    assert env.action_space.n == 3


@pytest.mark.parametrize("arm", [0, 2])
def test_sample_mean_of_an_arm_matches_its_mean_within_4_standard_errors(arm):
    sigma, pulls = 0.7, 10_000
    env = gym.make("GaussianBandit-v0", means=[0.3, -1.2, 1.5], sigma=sigma)
    env.reset(seed=0)
    rewards = []
    for _ in range(pulls):
        _, reward, terminated, _, _ = env.step(arm)
        assert terminated
        rewards.append(reward)
        env.reset()
    standard_error = sigma / np.sqrt(pulls)
    assert abs(np.mean(rewards) - env.unwrapped.means[arm]) < 4 * standard_error
    assert np.std(rewards) == pytest.approx(sigma, rel=0.05)


def test_regret_is_best_mean_minus_pulled_mean():
    env = gym.make("GaussianBandit-v0", means=[0.0, 1.0, 0.25])
    env.reset(seed=0)
    assert env.step(2)[4]["regret"] == pytest.approx(0.75)


@pytest.mark.parametrize("action", [3, -1, 1.5])
def test_pulling_a_missing_arm_raises(action):
    env = gym.make("GaussianBandit-v0", k=3)
    env.reset(seed=0)
    with pytest.raises(ValueError, match="action"):
        env.step(action)
