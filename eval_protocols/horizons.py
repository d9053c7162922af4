"""How many steps an episode of an env ID can take, for budgets, schedules and score bounds."""

from __future__ import annotations

from typing import Any

import ge_envs
from ge_envs.chain_mdp import episode_length


def horizon(env_id: str, env_kwargs: dict[str, Any]) -> int:
    """The most steps an episode of ``env_id`` can take: its time limit (1 if it has none).

    ``max_episode_steps`` in ``env_kwargs`` wins; the chain's limit is n + 9, which its
    registration cannot state since it depends on ``n``. An env without a time limit (the
    bandit: one pull per episode) counts one step.
    """
    if "max_episode_steps" in env_kwargs:
        return int(env_kwargs["max_episode_steps"])
    spec = ge_envs.find_spec(env_id)
    if spec.id == "ChainMDP-v0":
        return episode_length(int(env_kwargs.get("n", 10)))
    return spec.max_episode_steps or 1
