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


def _sync(k, n, encoding):
    return gym.vector.SyncVectorEnv(
        [lambda: gym.make("ChainMDP-v0", n=n, obs_encoding=encoding) for _ in range(k)],
        autoreset_mode=AutoresetMode.SAME_STEP,
    )


def _same(a, b):
    from gymnasium.utils.env_checker import data_equivalence

    return data_equivalence(a, b, exact=True)


@pytest.mark.parametrize(
    "n, k, encoding", [(3, 1, "thermometer"), (5, 3, "onehot"), (12, 4, "thermometer")]
)
def test_the_native_vector_env_gives_sync_vector_envs_outputs_and_infos_exactly(n, k, encoding):
    native, sync = (
        gym.make_vec("ChainMDP-v0", num_envs=k, n=n, obs_encoding=encoding),
        _sync(k, n, encoding),
    )
    assert _same(native.reset(seed=0), sync.reset(seed=0))
    rng = np.random.default_rng(1)
    for t in range(3 * (n + 9) + 2):
        actions = rng.integers(0, 2, size=k)
        assert _same(native.step(actions), sync.step(actions)), t
        if t % 7 == 3:  # reset a part of the chains mid-episode
            mask = rng.random(k) < 0.5
            mask[rng.integers(k)] = True
            assert _same(
                native.reset(options={"reset_mask": mask.copy()}),
                sync.reset(options={"reset_mask": mask.copy()}),
            ), t
    if k == 1:
        from gymnasium.utils.env_match import check_environments_match

        check_environments_match(
            gym.make_vec("ChainMDP-v0", num_envs=1, n=n, obs_encoding=encoding),
            _sync(1, n, encoding),
            num_steps=2 * (n + 9),
            info_comparison="equivalence",
        )


def test_bool_actions_are_an_error_not_a_mask():
    envs = gym.make_vec("ChainMDP-v0", num_envs=2, n=N)
    envs.reset(seed=0)
    with pytest.raises(ValueError, match="actions must be an integer array"):
        envs.step(np.ones(2, bool))


def test_a_bad_reset_mask_is_refused_as_gymnasium_does():
    envs = gym.make_vec("ChainMDP-v0", num_envs=3, n=N)
    with pytest.raises(TypeError, match="reset_mask"):
        envs.reset(options={"reset_mask": [True, False, False]})
    with pytest.raises(ValueError, match="reset_mask"):
        envs.reset(options={"reset_mask": np.zeros(3, bool)})


def test_the_chains_time_limit_is_visible_to_gymnasium_wrappers():
    env = gym.make("ChainMDP-v0", n=7)
    assert env.spec.max_episode_steps == 16
    wrapped = gym.wrappers.TimeAwareObservation(gym.make("ChainMDP-v0", n=7))
    obs, _ = wrapped.reset(seed=0)
    steps, done = 0, False
    while not done:
        obs, _, terminated, truncated, _ = wrapped.step(1)
        steps, done = steps + 1, terminated or truncated
    assert steps == 16 and obs[-1] == 16  # the elapsed steps, appended
    envs = gym.make_vec(
        "ChainMDP-v0",
        num_envs=2,
        n=7,
        vectorization_mode="sync",
        wrappers=[gym.wrappers.TimeAwareObservation],
    )
    assert envs.reset(seed=0)[0].shape == (2, 8)


def test_the_bandit_refuses_nan_means_and_any_render_mode_in_one_line():
    with pytest.raises(ValueError, match="means must be finite numbers"):
        gym.make("GaussianBandit-v0", means=[0.0, float("nan")])
    with pytest.raises(ValueError, match="render_mode must be None"):
        gym.make("GaussianBandit-v0", render_mode="human")


@pytest.mark.parametrize(
    "make",
    [
        lambda: gym.make("ChainMDP-v0", n=np.int64(5)),
        lambda: gym.make_vec("ChainMDP-v0", num_envs=np.int64(2), n=np.int64(6)),
        lambda: gym.make("GaussianBandit-v0", means=np.array([0.0, 1.0]), sigma=np.float64(0.5)),
    ],
)
def test_numpy_arguments_leave_a_spec_that_round_trips_through_json(make):
    spec = make().spec
    restored = gym.envs.registration.EnvSpec.from_json(spec.to_json())
    assert restored.kwargs == spec.kwargs
    assert all(type(v) in (int, float, str, list) for v in spec.kwargs.values()), spec.kwargs
