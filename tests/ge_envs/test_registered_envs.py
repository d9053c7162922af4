"""Checks every registered ID passes, in the manner of Gymnasium's own test_envs.py."""

import json
import subprocess
import sys
import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import ge_envs
from ge_envs.sparse import SPARSE_TASKS

MUJOCO_IDS = {env_id for env_id, task in SPARSE_TASKS.items() if task.base_id.endswith("-v5")}

# Warnings check_env gives the base Gymnasium tasks themselves (see test below), by name:
BASE_TASK_WARNINGS = {
    "wrapped env": "is different from the unwrapped version",  # check_env on gym.make(...)
    "unbounded observation low": "A Box observation space minimum value is -infinity",
    "unbounded observation high": "A Box observation space maximum value is infinity",
    "asymmetric action box": "we recommend using a symmetric and normalized space",
}


def warning_names(messages: list[str]) -> set[str]:
    names = {
        name for name, pattern in BASE_TASK_WARNINGS.items() if any(pattern in m for m in messages)
    }
    unnamed = [m for m in messages if not any(p in m for p in BASE_TASK_WARNINGS.values())]
    assert not unnamed, unnamed
    return names


def checker_warnings(env: gym.Env, env_id: str) -> list[str]:
    # MuJoCo's "human" render mode opens a GLFW window and aborts the process without a display.
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env, skip_render_check=env_id in MUJOCO_IDS)
    return [str(w.message) for w in caught]


def rollout(env_id: str, seed: int, steps: int = 100) -> list:
    env = gym.make(env_id)
    env.action_space.seed(seed)
    trace = [env.reset(seed=seed)[0]]
    for _ in range(steps):
        obs, reward, terminated, truncated, _ = env.step(env.action_space.sample())
        trace += [obs, reward, terminated, truncated]
        if terminated or truncated:
            trace.append(env.reset()[0])
    return trace


@pytest.mark.parametrize("env_id", [i for i in ge_envs.ENV_IDS if i not in SPARSE_TASKS])
def test_own_env_passes_check_env_without_warnings(env_id):
    assert checker_warnings(gym.make(env_id).unwrapped, env_id) == []


@pytest.mark.parametrize("env_id", list(SPARSE_TASKS))
def test_sparse_task_warns_only_as_its_base_task_does(env_id):
    base = warning_names(checker_warnings(gym.make(SPARSE_TASKS[env_id].base_id), env_id))
    ours = warning_names(checker_warnings(gym.make(env_id), env_id))
    assert ours <= base


@pytest.mark.parametrize("env_id", ge_envs.ENV_IDS)
def test_same_seed_gives_identical_rollouts(env_id):
    np.testing.assert_equal(rollout(env_id, seed=3), rollout(env_id, seed=3))


@pytest.mark.parametrize("env_id", ge_envs.ENV_IDS)
def test_spec_json_round_trips(env_id):
    spec = gym.make(env_id).spec
    restored = gym.envs.registration.EnvSpec.from_json(spec.to_json())
    assert restored == spec
    assert json.loads(restored.to_json()) == json.loads(spec.to_json())
    gym.make(restored).reset(seed=0)


def test_ids_with_module_prefix_make_in_a_fresh_interpreter():
    code = 'import gymnasium as gym; print(gym.make("ge_envs:ChainMDP-v0", n=100).unwrapped.n)'
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert result.returncode == 0, result.stderr
    assert result.stdout.strip() == "100"


def test_register_envs_idiom_and_every_id_is_registered():
    gym.register_envs(ge_envs)
    assert set(ge_envs.ENV_IDS) <= set(gym.registry)
