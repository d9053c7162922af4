"""Every bad kwarg raises ValueError naming the argument (and the allowed values)."""

import gymnasium as gym
import pytest

import ge_envs  # noqa: F401

BAD_KWARGS = [
    ("ChainMDP-v0", {"n": 2}, r"n must be an integer >= 3"),
    ("ChainMDP-v0", {"n": -5}, r"n must be an integer >= 3"),
    ("ChainMDP-v0", {"n": 10.0}, r"n must be an integer >= 3"),
    ("ChainMDP-v0", {"n": "10"}, r"n must be an integer >= 3"),
    ("ChainMDP-v0", {"n": True}, r"n must be an integer >= 3"),
    (
        "ChainMDP-v0",
        {"obs_encoding": "binary"},
        r"obs_encoding must be one of .*thermometer.*onehot",
    ),
    ("ChainMDP-v0", {"render_mode": "video"}, r"render_mode must be one of"),
    ("GaussianBandit-v0", {"k": 0}, r"k must be an integer >= 1"),
    ("GaussianBandit-v0", {"k": 2.5}, r"k must be an integer >= 1"),
    ("GaussianBandit-v0", {"sigma": 0.0}, r"sigma must be a number > 0"),
    ("GaussianBandit-v0", {"sigma": -1.0}, r"sigma must be a number > 0"),
    ("GaussianBandit-v0", {"k": 3, "means": [0.0, 1.0]}, r"means must have length k=3"),
]


@pytest.mark.parametrize("env_id, kwargs, message", BAD_KWARGS)
def test_bad_kwarg_raises_value_error_naming_it(env_id, kwargs, message):
    with pytest.raises(ValueError, match=message):
        gym.make(env_id, **kwargs)


@pytest.mark.parametrize("kwargs", [{"n": 2}, {"obs_encoding": "binary"}])
def test_vector_chain_rejects_the_same_bad_kwargs(kwargs):
    with pytest.raises(ValueError, match=next(iter(kwargs))):
        gym.make_vec("ChainMDP-v0", num_envs=2, **kwargs)
