import gymnasium as gym
import numpy as np
import pytest
from gymnasium.vector import AutoresetMode

import ge_envs  # noqa: F401
from ge_envs.chain_mdp import ChainMDPVectorEnv

K, N = 64, 7


def test_make_vec_uses_the_native_vector_env_with_autoreset_metadata():
    envs = gym.make_vec("ChainMDP-v0", num_envs=K, n=N)
    assert isinstance(envs.unwrapped, ChainMDPVectorEnv)
    assert envs.metadata["autoreset_mode"] is AutoresetMode.SAME_STEP
    assert envs.observation_space.shape == (K, N)


@pytest.mark.parametrize("encoding", ["thermometer", "onehot"])
def test_vector_env_matches_single_envs_step_by_step_through_autoreset(encoding):
    seeds = list(range(100, 100 + K))
    envs = gym.make_vec("ChainMDP-v0", num_envs=K, n=N, obs_encoding=encoding)
    singles = [gym.make("ChainMDP-v0", n=N, obs_encoding=encoding) for _ in range(K)]
    obs, info = envs.reset(seed=seeds)
    first = [env.reset(seed=s) for env, s in zip(singles, seeds, strict=True)]
    np.testing.assert_array_equal(obs, [o for o, _ in first])
    np.testing.assert_array_equal(info["state"], [i["state"] for _, i in first])
    rng = np.random.default_rng(0)
    episodes_ended = 0
    for _ in range(3 * (N + 9) + 5):
        actions = rng.integers(0, 2, size=K)
        obs, reward, terminated, truncated, info = envs.step(actions)
        for i, env in enumerate(singles):
            s_obs, s_reward, s_terminated, s_truncated, s_info = env.step(int(actions[i]))
            assert reward[i] == s_reward
            assert terminated[i] == s_terminated and truncated[i] == s_truncated
            if s_truncated:
                np.testing.assert_array_equal(info["final_obs"][i], s_obs)
                assert info["final_info"]["state"][i] == s_info["state"]
                s_obs, s_info = env.reset()
            np.testing.assert_array_equal(obs[i], s_obs)
            assert info["state"][i] == s_info["state"]
        episodes_ended += int(truncated.all())
    assert episodes_ended == 3


def test_vector_env_rejects_actions_outside_the_space():
    envs = gym.make_vec("ChainMDP-v0", num_envs=3, n=N)
    envs.reset(seed=0)
    for bad in ([0, 1, 2], [0, -1, 1], [0, 1], [0.0, 1.0, 1.0]):
        with pytest.raises(ValueError, match="actions"):
            envs.step(np.array(bad))


def test_vector_env_rejects_bad_num_envs_and_seed_list():
    with pytest.raises(ValueError, match="num_envs"):
        ChainMDPVectorEnv(num_envs=0, n=N)
    with pytest.raises(ValueError, match="seed"):
        ChainMDPVectorEnv(num_envs=2, n=N).reset(seed=[1, 2, 3])


def test_vector_env_renders_one_line_per_chain():
    envs = ChainMDPVectorEnv(num_envs=2, n=3, render_mode="ansi")
    envs.reset(seed=0)
    envs.step(np.array([1, 0]))
    assert envs.render() == "s1 [o o A] s3\ns1 [A o o] s3"
