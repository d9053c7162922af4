"""An agent's saved file: its format, and the checks and compatibility rules of loading one.

A file is a mapping loadable with ``torch.load(path, weights_only=True)``: a header that says
which agent it holds (format, algorithm, config, seeds, spaces) and the learner's own parts
(networks, optimizer, counters, random streams, the acting rule's state). ``load_agent``
rebuilds an agent from the header alone. Files saved before a config field existed load with
the value that ran before it (``with_added_fields``).
"""

from __future__ import annotations

import copy
import dataclasses
from typing import TYPE_CHECKING, Any

import gymnasium as gym
import numpy as np
import torch

from ge_agents.config import LearnerConfig

if TYPE_CHECKING:
    from ge_agents.learner import Learner

STATE_FORMAT = 2
ADDED_FIELDS = {"target_action": "sampled"}
"""Config fields added since the state format, each with the value that runs as before it."""
PER_SEED_LISTS = ("seeds", "numpy_streams", "torch_streams")
"""Header and part entries that are lists of one item per seed."""


def state_record(learner: Learner, parts: dict[str, Any], seed_index: int | None) -> dict:
    """The file's mapping: the header of ``learner`` and its ``parts``, copied.

    With ``seed_index``, seed ``seed_index`` alone (every tensor with a leading seed axis
    sliced to it, unbatched), loadable into a one-seed agent.
    """
    state = {
        "format": STATE_FORMAT,
        "algorithm": learner.algorithm.name,
        "config": config_record(learner.seed_configs),
        "seeds": learner.seeds,
        "spaces": [learner.obs_dim, learner.num_actions],
        "observation_space": space_record(learner.observation_space),
        "action_space": space_record(learner.action_space),
        "batched": learner.batched,
        **parts,
    }
    if seed_index is None:
        return copy.deepcopy(state)
    state = _select_seeds(state, seed_index, learner.num_seeds)
    for key in PER_SEED_LISTS:
        state[key] = state[key][seed_index : seed_index + 1]
    state["batched"] = False
    state["config"] = dataclasses.asdict(learner.seed_configs[seed_index])
    return state


def read_state(path, learner: Learner) -> dict:
    """The state saved at ``path``, or ``ValueError`` unless it is of ``learner``'s agent.

    The same format, algorithm, spaces, number of seeds and config (the fields added since the
    file was saved at their old values); a config that differs names its fields.
    """
    state = torch.load(path, weights_only=True)
    if state.get("format") != STATE_FORMAT:
        raise ValueError(f"{path} has state format {state.get('format')}, not {STATE_FORMAT}")
    expected = {
        "algorithm": learner.algorithm.name,
        "spaces": [learner.obs_dim, learner.num_actions],
        "num_seeds": learner.num_seeds,
        "action_dim": learner.action_dim,
    }
    found = {
        "algorithm": state["algorithm"],
        "spaces": state["spaces"],
        "num_seeds": len(state["seeds"]),
        "action_dim": state.get("action_dim"),
    }
    if found != expected:
        raise ValueError(f"{path} holds {found}, this agent is {expected}")
    saved = with_added_fields(state["config"], learner.returns.regularized)
    own = config_record(learner.seed_configs)
    if saved != own:
        raise ValueError(f"{path} was saved with other config values: {_differing(saved, own)}")
    return state


def config_record(configs: list[LearnerConfig]) -> dict | list[dict]:
    """The config as saved: one mapping, or one per seed where seeds' configs differ."""
    records = [dataclasses.asdict(c) for c in configs]
    return records[0] if all(r == records[0] for r in records) else records


def with_added_fields(record: dict | list[dict], regularized: bool) -> dict | list[dict]:
    """A saved config record, with the fields added since it was saved at their old values.

    ``hidden_prior_scale`` is None (one prior for every layer, as such files ran) where a file's
    agent had GE's Gaussian prior (``regularized``, a ``prior_scale``); elsewhere it did nothing
    and is the default, so that those files load into agents built with the defaults.
    """
    if isinstance(record, list):
        return [with_added_fields(r, regularized) for r in record]
    added = {k: v for k, v in ADDED_FIELDS.items() if k not in record}
    if "hidden_prior_scale" not in record:
        had_prior = regularized and record.get("prior_scale") is not None
        added["hidden_prior_scale"] = None if had_prior else LearnerConfig.hidden_prior_scale
    return {**record, **added}


def _differing(saved: dict | list[dict], own: dict | list[dict]) -> str:
    """Each config field whose saved value is not this agent's, as "field: saved != own"."""
    saved, own = (r if isinstance(r, list) else [r] for r in (saved, own))
    if len(saved) != len(own):
        return f"configs for {len(saved)} seeds != {len(own)}"
    pairs = {}
    for a, b in zip(saved, own, strict=True):
        for k in sorted(a.keys() | b.keys()):
            values = a.get(k, "missing"), b.get(k, "missing")
            if values[0] != values[1]:
                pairs[k] = values
    return ", ".join(f"{k}: {x!r} != {y!r}" for k, (x, y) in pairs.items())


def _select_seeds(value: Any, index: int, num_seeds: int) -> Any:
    """Slice every tensor with a leading seed axis to seed ``index`` (kept as an axis of 1)."""
    if isinstance(value, dict):
        return {k: _select_seeds(v, index, num_seeds) for k, v in value.items()}
    if isinstance(value, list):
        return [_select_seeds(v, index, num_seeds) for v in value]
    if isinstance(value, torch.Tensor) and value.ndim > 0 and value.shape[0] == num_seeds:
        return value[index : index + 1].clone()
    return value


def space_record(space: gym.Space) -> dict[str, Any]:
    """A ``Discrete`` or ``Box`` as plain values and tensors, loadable with ``weights_only``."""
    if isinstance(space, gym.spaces.Discrete):
        return {"n": int(space.n)}
    return {
        "low": torch.from_numpy(np.asarray(space.low, dtype=np.float64)),
        "high": torch.from_numpy(np.asarray(space.high, dtype=np.float64)),
        "dtype": str(space.dtype),
    }


def space_from_record(record: dict[str, Any]) -> gym.Space:
    """The space ``space_record`` describes."""
    if "n" in record:
        return gym.spaces.Discrete(record["n"])
    dtype = np.dtype(record["dtype"])
    low, high = (record[key].numpy().astype(dtype) for key in ("low", "high"))
    return gym.spaces.Box(low, high, dtype=dtype)
