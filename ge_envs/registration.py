"""Every ``register`` call of the package, grouped by family."""

from __future__ import annotations

import importlib

import gymnasium as gym
from gymnasium.envs.registration import EnvSpec, WrapperSpec

from ge_envs.sparse import SPARSE_TASKS


def register_chain() -> None:
    """Register ``ChainMDP-v0`` and its native vector env (the env sets its own time limit)."""
    gym.register(
        id="ChainMDP-v0",
        entry_point="ge_envs.chain_mdp:make_chain_env",
        vector_entry_point="ge_envs.chain_mdp:ChainMDPVectorEnv",
        reward_threshold=10.0,
    )


def register_sparse_tasks() -> None:
    """Register each sparse task as its base task's entry point plus ``SparseReward``."""
    for env_id, task in SPARSE_TASKS.items():
        base = gym.spec(task.base_id)
        wrapper = WrapperSpec(
            name="SparseReward",
            entry_point="ge_envs.sparse:SparseReward",
            kwargs={"terminal_reward": task.terminal_reward},
        )
        gym.register(
            id=env_id,
            entry_point=base.entry_point,
            max_episode_steps=base.max_episode_steps,
            kwargs=dict(base.kwargs),
            additional_wrappers=(wrapper,),
        )


def register_bandit() -> None:
    """Register ``GaussianBandit-v0``."""
    gym.register(id="GaussianBandit-v0", entry_point="ge_envs.bandit:GaussianBanditEnv")


def register_all() -> None:
    """Register every ID of the package; registering twice is harmless."""
    for register in (register_chain, register_sparse_tasks, register_bandit):
        register()


ENV_IDS = ("ChainMDP-v0", *SPARSE_TASKS, "GaussianBandit-v0")


def find_spec(env_id: str) -> EnvSpec:
    """The registered spec of ``env_id``: one of ours, any registered ID, or ``module:ID``.

    A ``module:ID`` (Gymnasium's convention, ``gym.make("my_package.envs:MyEnv-v0")``) imports
    ``module`` first, which registers ``ID``. An ID still unknown, or a module that cannot be
    imported, is a ``ValueError`` that names it.

    >>> find_spec("ge_envs:ChainMDP-v0").id
    'ChainMDP-v0'
    """
    module, _, name = env_id.rpartition(":")
    if module:
        try:
            importlib.import_module(module)
        except ImportError as error:
            raise ValueError(
                f"cannot import {module!r}, the module of env ID {env_id!r} ({error}); it must "
                "be importable: installed, or in a folder on PYTHONPATH"
            ) from error
    if name not in gym.registry:
        where = f" once {module!r} is imported" if module else ""
        raise ValueError(f"unknown env ID {env_id!r}{where}; e.g. {', '.join(ENV_IDS)}")
    return gym.registry[name]
