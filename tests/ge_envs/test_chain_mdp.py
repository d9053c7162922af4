import gymnasium as gym
import numpy as np
import pytest

import ge_envs  # noqa: F401  (registers the IDs)
from ge_envs.chain_mdp import START_STATE, optimal_values

SIZES = [3, 10, 50, 100]


def run_policy(n: int, action: int) -> tuple[float, int, list[int]]:
    env = gym.make("ChainMDP-v0", n=n)
    _, info = env.reset(seed=0)
    total, steps, states, done = 0.0, 0, [info["state"]], False
    while not done:
        _, reward, terminated, truncated, info = env.step(action)
        assert not terminated
        total, steps, done = total + reward, steps + 1, truncated
        states.append(info["state"])
    return total, steps, states


@pytest.mark.parametrize("n", SIZES)
def test_value_iteration_over_P_gives_optimal_return_11(n):
    env = gym.make("ChainMDP-v0", n=n).unwrapped
    assert optimal_values(env.P, n + 9)[START_STATE] == pytest.approx(11.0)


@pytest.mark.parametrize("n", SIZES)
def test_always_right_returns_11_and_always_left_returns_n_plus_8_thousandths(n):
    assert run_policy(n, 1)[0] == pytest.approx(11.0)
    assert run_policy(n, 0)[0] == pytest.approx((n + 8) / 1000)


@pytest.mark.parametrize("n", SIZES)
def test_every_episode_lasts_exactly_n_plus_9_steps(n):
    rng = np.random.default_rng(n)
    env = gym.make("ChainMDP-v0", n=n)
    for episode in range(3):
        env.reset(seed=episode)
        for step in range(1, n + 10):
            _, _, terminated, truncated, _ = env.step(int(rng.integers(2)))
            assert not terminated
            assert truncated == (step == n + 9)


def test_info_state_follows_the_moves():
    _, _, states = run_policy(5, 1)
    assert states[:5] == [1, 2, 3, 4, 4]
    env = gym.make("ChainMDP-v0", n=5)
    _, info = env.reset(seed=0)
    moves = [1, 1, 0, 0, 0, 1]
    expected = [2, 3, 2, 1, 0, 0]
    assert [env.step(a)[4]["state"] for a in moves] == expected


@pytest.mark.parametrize("encoding", ["thermometer", "onehot"])
def test_ends_are_absorbing_under_both_actions(encoding):
    env = gym.make("ChainMDP-v0", n=6, obs_encoding=encoding).unwrapped
    for end in (0, 5):
        for action in (0, 1):
            assert env.P[end][action] == [(1.0, end, env.P[end][action][0][2], False)]
            env.reset(seed=0)
            env.state = end
            _, reward, _, _, info = env.step(action)
            assert info["state"] == end
            assert reward == (1e-3 if end == 0 else 1.0)


def test_step_entering_an_end_pays_zero():
    env = gym.make("ChainMDP-v0", n=3)
    env.reset(seed=0)
    assert env.step(1)[1] == 0.0
    env.reset(seed=0)
    assert env.step(0)[1] == 0.0


def test_thermometer_observation_has_first_i_plus_1_entries_set():
    env = gym.make("ChainMDP-v0", n=4)
    obs, _ = env.reset(seed=0)
    np.testing.assert_array_equal(obs, [1, 1, 0, 0])
    assert obs.dtype == np.float32
    np.testing.assert_array_equal(env.step(1)[0], [1, 1, 1, 0])
    np.testing.assert_array_equal(env.step(1)[0], [1, 1, 1, 1])
    env.reset()
    np.testing.assert_array_equal(env.step(0)[0], [1, 0, 0, 0])


def test_onehot_observation_has_entry_i_set():
    env = gym.make("ChainMDP-v0", n=4, obs_encoding="onehot")
    obs, _ = env.reset(seed=0)
    np.testing.assert_array_equal(obs, [0, 1, 0, 0])
    np.testing.assert_array_equal(env.step(1)[0], [0, 0, 1, 0])
    env.reset()
    np.testing.assert_array_equal(env.step(0)[0], [1, 0, 0, 0])


def test_returned_observation_is_a_copy():
    env = gym.make("ChainMDP-v0", n=4)
    obs, _ = env.reset(seed=0)
    obs[:] = 7
    np.testing.assert_array_equal(env.reset()[0], [1, 1, 0, 0])


def test_renders_ansi_and_rgb_array():
    env = gym.make("ChainMDP-v0", n=4, render_mode="ansi")
    env.reset(seed=0)
    assert env.render() == "s1 [o A o o] s4"
    env = gym.make("ChainMDP-v0", n=4, render_mode="rgb_array")
    env.reset(seed=0)
    image = env.render()
    assert image.shape == (16, 64, 3) and image.dtype == np.uint8
    agent_cell = image[8, 16 + 8]
    np.testing.assert_array_equal(agent_cell, [220, 50, 50])


@pytest.mark.parametrize("action", [2, -1, 0.5, "1", None])
def test_action_outside_the_space_raises(action):
    env = gym.make("ChainMDP-v0", n=4)
    env.reset(seed=0)
    with pytest.raises(ValueError, match="action"):
        env.step(action)
