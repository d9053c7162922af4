"""Protocol files: load YAML strictly, validate, resolve ``scales`` and ``grid``.

A protocol is data. Its keys equal the dataclass fields below, and loading is strict: an unknown
key, a wrong type or a bad value is a ``ProtocolError`` whose one line names the file, the key
path and what is allowed. ``yaml.safe_load`` only.
"""

from __future__ import annotations

import copy
import dataclasses
import importlib
import itertools
import re
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import gymnasium as gym
import yaml

import ge_envs
from eval_protocols.builtins import builtin_names, builtin_path
from ge_agents import ALGORITHMS, resolve_config
from ge_agents.algorithms import action_mismatch

NAME_PATTERN = re.compile(r"^[a-z0-9-]+$")
TOP_KEYS = (
    "name",
    "description",
    "env",
    "agents",
    "seeds",
    "budget",
    "metrics",
    "grid",
    "tune",
    "scales",
)
REQUIRED_KEYS = ("name", "env", "agents", "seeds", "budget")
ENV_KEYS = ("id", "kwargs")
AGENT_KEYS = ("algorithm", "config")
BUDGET_KEYS = ("iterations", "episodes_per_iteration", "eval_episodes")
METRICS_KEYS = ("window", "state_visits", "trajectories", "solve_threshold")
TRAJECTORY_KEYS = ("iterations",)
TUNE_KEYS = ("seeds", "grid", "select")
SELECT_RULES = ("highest-final-mean", "highest-final-median")


class ProtocolError(ValueError):
    """A protocol file that does not follow the schema; the message is one line."""


@dataclass(frozen=True)
class AgentSpec:
    """One agent of a protocol: an algorithm and its config overrides."""

    algorithm: str
    config: dict[str, Any] = field(default_factory=dict)


@dataclass(frozen=True)
class Budget:
    """Training length: ``iterations`` x ``episodes_per_iteration`` episodes per run."""

    iterations: int
    episodes_per_iteration: int = 20
    eval_episodes: int = 0

    @property
    def episodes(self) -> int:
        """Training episodes per run."""
        return self.iterations * self.episodes_per_iteration


@dataclass(frozen=True)
class Metrics:
    """What to record beyond the result rows."""

    window: int = 20
    state_visits: bool = False
    trajectory_iterations: tuple[int, ...] = ()
    solve_threshold: float | None = None
    """The windowed metric that counts as solved (None: the task's, ``solve_threshold``)."""


@dataclass(frozen=True)
class Tune:
    """Tune, then evaluate: each grid agent's point is chosen on seeds never reported.

    ``ge-eval run`` trains every point of ``grid`` on ``seeds`` (disjoint from the protocol's),
    picks per agent the point whose final windowed training metric has the highest mean (or
    median, ``select``) over those seeds, ties to the first in grid order, then trains the
    protocol's seeds at that point only.
    """

    seeds: tuple[int, ...]
    grid: dict[str, dict[str, list]]
    select: str = "highest-final-mean"


@dataclass(frozen=True)
class Run:
    """One (agent, grid point) of a protocol; its seeds run in lockstep batches."""

    label: str  # agent label, with ``__<grid point>`` for a grid run
    agent: str
    grid_point: str  # "" or "rho=-1.0,sigma=0.1"
    algorithm: str
    config: dict[str, Any]


@dataclass(frozen=True)
class Protocol:
    """A validated, resolved protocol."""

    name: str
    description: str
    env_id: str
    env_kwargs: dict[str, Any]
    agents: dict[str, AgentSpec]
    seeds: tuple[int, ...]
    budget: Budget
    metrics: Metrics
    grid: dict[str, dict[str, list]]
    source: dict[str, Any]  # the resolved mapping, written as protocol.yaml
    tune: Tune | None = None
    phase: str = ""
    """"" for the protocol itself, "tuning" for its tuning sweep (``tuning()``)."""

    @property
    def folder(self) -> str:
        """Where its runs live under ``OUT``: ``<name>``, or ``<name>/tuning`` when tuning."""
        return f"{self.name}/{self.phase}" if self.phase else self.name

    def tuning(self) -> Protocol:
        """The tuning sweep: the tuned agents on the tuning seeds, over the tuning grid."""
        return dataclasses.replace(
            self,
            agents={label: self.agents[label] for label in self.tune.grid},
            seeds=self.tune.seeds,
            grid=self.tune.grid,
            tune=None,
            phase="tuning",
        )

    def evaluation(self, chosen: dict[str, dict[str, Any]]) -> Protocol:
        """The protocol with each tuned agent's config set to its chosen grid point."""
        agents = dict(self.agents)
        for label, point in chosen.items():
            agents[label] = AgentSpec(agents[label].algorithm, {**agents[label].config, **point})
        return dataclasses.replace(self, agents=agents, tune=None)

    def only(self, labels: Iterable[str]) -> Protocol:
        """The protocol's part that trains agents ``labels`` (those it has); its file unchanged.

        A part's runs are the whole protocol's, bit for bit (a run's seeds depend on its task
        and seed index alone), so parts swept apart fill one results folder as one sweep would.
        """
        keep = set(labels)
        agents = {k: v for k, v in self.agents.items() if k in keep}
        grid = {k: v for k, v in self.grid.items() if k in keep}
        tune = self.tune
        if tune is not None:
            tuned = {k: v for k, v in tune.grid.items() if k in keep}
            tune = dataclasses.replace(tune, grid=tuned) if tuned else None
        return dataclasses.replace(self, agents=agents, grid=grid, tune=tune)

    def runs(self) -> list[Run]:
        """Every (agent, grid point), in file order; a grid agent has one run per point."""
        runs = []
        for label, agent in self.agents.items():
            axes = self.grid.get(label, {})
            for values in itertools.product(*axes.values()):
                point = dict(zip(axes, values, strict=True))
                key = ",".join(f"{k}={v}" for k, v in point.items())
                runs.append(
                    Run(
                        label=f"{label}__{key}" if key else label,
                        agent=label,
                        grid_point=key,
                        algorithm=agent.algorithm,
                        config={**agent.config, **point},
                    )
                )
        return runs


def _fail(source: str, path: str, message: str) -> None:
    raise ProtocolError(f"{source}: {path}: {message}")


def _check_keys(source: str, path: str, value: Any, allowed, required=()) -> dict:
    """A mapping with only ``allowed`` keys and every ``required`` one."""
    if not isinstance(value, dict):
        _fail(source, path, f"must be a mapping with keys {list(allowed)}, got {value!r}")
    for key in value:
        if key not in allowed:
            _fail(
                source,
                f"{path}.{key}" if path else str(key),
                f"unknown key; allowed keys: {list(allowed)}",
            )
    for key in required:
        if key not in value:
            _fail(source, f"{path}.{key}" if path else key, "required key is missing")
    return value


def _check_int(source: str, path: str, value: Any, minimum: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or value < minimum:
        _fail(source, path, f"must be an integer >= {minimum}, got {value!r}")
    return value


def _deep_merge(base: dict, overrides: dict) -> dict:
    """``base`` with ``overrides`` applied; nested mappings merge, anything else replaces."""
    merged = copy.deepcopy(base)
    for key, value in overrides.items():
        if isinstance(value, dict) and isinstance(merged.get(key), dict):
            merged[key] = _deep_merge(merged[key], value)
        else:
            merged[key] = copy.deepcopy(value)
    return merged


IMPORT_HINT = (
    "make its module importable where ge-eval runs: `pip install -e` its package, or add its "
    "folder to PYTHONPATH"
)


def is_outside_agent(algorithm: str) -> bool:
    """An ``algorithm`` of the form ``package.module:Factory`` names an outside agent."""
    return ":" in algorithm


def load_outside_agent(algorithm: str):
    """Import the factory named by ``package.module:Factory``."""
    module, _, attr = algorithm.partition(":")
    return getattr(importlib.import_module(module), attr)


def _check_agent(source: str, path: str, value: Any, check_agents: bool = True) -> AgentSpec:
    value = _check_keys(source, path, value, AGENT_KEYS, required=("algorithm",))
    algorithm, config = value["algorithm"], value.get("config", {}) or {}
    if not isinstance(algorithm, str):
        _fail(source, f"{path}.algorithm", f"must be a string, got {algorithm!r}")
    if not isinstance(config, dict):
        _fail(source, f"{path}.config", f"must be a mapping of config fields, got {config!r}")
    if not check_agents:  # reading results: the agents as written, none imported
        return AgentSpec(algorithm, dict(config))
    if is_outside_agent(algorithm):
        try:
            load_outside_agent(algorithm)
        except (ImportError, AttributeError) as error:
            _fail(
                source,
                f"{path}.algorithm",
                f"cannot import outside agent {algorithm!r}: {error}; {IMPORT_HINT}",
            )
        return AgentSpec(algorithm, dict(config))
    if algorithm not in ALGORITHMS:
        allowed = [*ALGORITHMS, "package.module:Factory"]
        _fail(source, f"{path}.algorithm", f"unknown algorithm {algorithm!r}; allowed: {allowed}")
    try:
        resolve_config(algorithm, config)  # the config as it will run
    except (TypeError, ValueError) as error:
        _fail(source, f"{path}.config", str(error))
    return AgentSpec(algorithm, dict(config))


def _check_env(source: str, value: Any) -> tuple[str, dict, gym.Space]:
    value = _check_keys(source, "env", value, ENV_KEYS, required=("id",))
    env_id, kwargs = value["id"], value.get("kwargs", {}) or {}
    if not isinstance(env_id, str):
        _fail(source, "env.id", f"must be an env ID (text), got {env_id!r}")
    try:
        ge_envs.find_spec(env_id)
    except ValueError as error:
        _fail(source, "env.id", str(error))
    if not isinstance(kwargs, dict):
        _fail(source, "env.kwargs", f"must be a mapping, got {kwargs!r}")
    try:
        env = gym.make(env_id, **kwargs)
    except (TypeError, ValueError) as error:
        _fail(source, "env.kwargs", str(error).splitlines()[0])
    action_space = env.action_space
    env.close()
    return env_id, dict(kwargs), action_space


def _check_action_kind(source: str, label: str, algorithm: str, env_id: str, space) -> None:
    """A built-in algorithm must fit the env's actions: value learners discrete, ddpg a Box."""
    mismatch = None if is_outside_agent(algorithm) else action_mismatch(algorithm, space)
    if mismatch:
        kind, allowed = mismatch
        _fail(
            source,
            f"agents.{label}.algorithm",
            f"{algorithm!r} cannot act in {env_id}, whose actions are {kind}; allowed: {allowed}",
        )


def _check_seeds(source: str, value: Any, path: str = "seeds") -> tuple[int, ...]:
    if isinstance(value, int) and not isinstance(value, bool):
        return tuple(range(_check_int(source, path, value, 1)))
    if not isinstance(value, list) or not value:
        _fail(source, path, f"must be a count >= 1 or a non-empty list of seeds, got {value!r}")
    for i, seed in enumerate(value):
        _check_int(source, f"{path}[{i}]", seed, 0)
    if len(set(value)) != len(value):
        _fail(source, path, f"must not repeat a seed, got {value!r}")
    return tuple(value)


def _check_tune(
    source: str, value: Any, agents: dict[str, AgentSpec], seeds: tuple[int, ...], grid: dict
) -> Tune | None:
    if value is None:
        return None
    value = _check_keys(source, "tune", value, TUNE_KEYS, required=("seeds", "grid"))
    tune_seeds = _check_seeds(source, value["seeds"], "tune.seeds")
    shared = sorted(set(tune_seeds) & set(seeds))
    if shared:
        _fail(source, "tune.seeds", f"must be disjoint from seeds; both have {shared}")
    if not value["grid"]:
        _fail(source, "tune.grid", "must map at least one agent label to its grid")
    tune_grid = _check_grid(source, value["grid"], agents, "tune.grid")
    for label in tune_grid:
        if label in grid:
            _fail(
                source,
                f"tune.grid.{label}",
                "this agent also has a grid; a tuned agent is evaluated at its chosen point only",
            )
    select = value.get("select", "highest-final-mean")
    if select not in SELECT_RULES:
        _fail(source, "tune.select", f"unknown rule {select!r}; allowed: {list(SELECT_RULES)}")
    return Tune(tune_seeds, tune_grid, select)


def _check_budget(source: str, value: Any) -> Budget:
    value = _check_keys(source, "budget", value, BUDGET_KEYS, required=("iterations",))
    minimums = {"iterations": 1, "episodes_per_iteration": 1, "eval_episodes": 0}
    return Budget(
        **{k: _check_int(source, f"budget.{k}", v, minimums[k]) for k, v in value.items()}
    )


def _check_metrics(source: str, value: Any, env_id: str) -> Metrics:
    value = _check_keys(source, "metrics", value or {}, METRICS_KEYS)
    window = _check_int(source, "metrics.window", value.get("window", 20), 1)
    visits = value.get("state_visits", False)
    if not isinstance(visits, bool):
        _fail(source, "metrics.state_visits", f"must be true or false, got {visits!r}")
    if visits and not env_id.endswith("ChainMDP-v0"):
        _fail(source, "metrics.state_visits", f"needs info['state'] (ChainMDP-v0), not {env_id}")
    iterations: tuple[int, ...] = ()
    if "trajectories" in value:
        traj = _check_keys(
            source, "metrics.trajectories", value["trajectories"], TRAJECTORY_KEYS, ("iterations",)
        )
        if not isinstance(traj["iterations"], list) or not traj["iterations"]:
            _fail(
                source, "metrics.trajectories.iterations", "must be a non-empty list of iterations"
            )
        for i, it in enumerate(traj["iterations"]):
            _check_int(source, f"metrics.trajectories.iterations[{i}]", it, 0)
        iterations = tuple(traj["iterations"])
    threshold = value.get("solve_threshold")
    if threshold is not None and (
        isinstance(threshold, bool) or not isinstance(threshold, int | float)
    ):
        _fail(source, "metrics.solve_threshold", f"must be a number, got {threshold!r}")
    return Metrics(window, visits, iterations, None if threshold is None else float(threshold))


def _check_grid(
    source: str, value: Any, agents: dict[str, AgentSpec], path: str = "grid"
) -> dict[str, dict[str, list]]:
    _check_keys(source, path, value or {}, list(agents))
    grid = {}
    for label, axes in (value or {}).items():
        if not isinstance(axes, dict) or not axes:
            _fail(source, f"{path}.{label}", "must map config fields to non-empty lists of values")
        for key, values in axes.items():
            if not isinstance(values, list) or not values:
                _fail(
                    source,
                    f"{path}.{label}.{key}",
                    f"must be a non-empty list of values, got {values!r}",
                )
            for v in values:
                _check_agent(
                    source,
                    f"{path}.{label}.{key}",
                    {
                        "algorithm": agents[label].algorithm,
                        "config": {**agents[label].config, key: v},
                    },
                )
            if len({str(v) for v in values}) != len(values):
                _fail(source, f"{path}.{label}.{key}", f"repeats a value: {values!r}")
        grid[label] = {k: list(v) for k, v in axes.items()}
    return grid


def parse(raw: Any, source: str, scale: str | None = None, check_agents: bool = True) -> Protocol:
    """Validate a protocol mapping (from ``source``), applying the named ``scale`` first.

    Every scale is validated, used or not, so a typo in one is found at once. Without
    ``check_agents`` the agents are taken as written: an outside agent's module is not imported
    and a built-in's config is not checked (to read results only).
    """
    raw = _check_keys(source, "", raw, TOP_KEYS, REQUIRED_KEYS)
    scales = raw.get("scales", {}) or {}
    if not isinstance(scales, dict) or not all(isinstance(v, dict) for v in scales.values()):
        _fail(source, "scales", "must map scale names to mappings of overrides")
    if scale is None:
        protocol = _parse_resolved(raw, source, check_agents)  # the file's own mistakes first
        for other in scales:  # a typo in any scale is an error now, not when it is used
            _check_scale(raw, source, other, check_agents)
        return protocol
    if scale not in scales:
        _fail(source, "scales", f"unknown scale {scale!r}; this protocol has {list(scales)}")
    # a mistake in the file itself is named as such, not by the scale
    _parse_resolved(raw, source, check_agents)
    return _check_scale(raw, source, scale, check_agents)


def _check_scale(raw: dict, source: str, scale: str, check_agents: bool) -> Protocol:
    """The protocol with ``scales[scale]`` merged in; errors say they come from that scale."""
    overrides = raw["scales"][scale]
    if "scales" in overrides or "name" in overrides:
        _fail(source, f"scales.{scale}", "may not override name or scales")
    try:
        merged = _check_keys(source, "", _deep_merge(raw, overrides), TOP_KEYS, REQUIRED_KEYS)
        return _parse_resolved(merged, source, check_agents)
    except ProtocolError as error:
        detail = str(error).removeprefix(f"{source}: ")
        raise ProtocolError(f"{source}: scales.{scale} applied: {detail}") from None


def _parse_resolved(raw: dict, source: str, check_agents: bool = True) -> Protocol:
    """Validate a protocol mapping whose scale, if any, is already merged in."""
    name = raw["name"]
    if not isinstance(name, str) or not NAME_PATTERN.match(name):
        _fail(source, "name", f"must match [a-z0-9-]+, got {name!r}")
    description = raw.get("description", "")
    if not isinstance(description, str):
        _fail(source, "description", f"must be a string, got {description!r}")
    env_id, env_kwargs, action_space = _check_env(source, raw["env"])
    if not isinstance(raw["agents"], dict) or not raw["agents"]:
        _fail(source, "agents", "must map at least one agent label to {algorithm, config}")
    agents = {}
    for label, agent in raw["agents"].items():
        if not isinstance(label, str) or not NAME_PATTERN.match(label):
            _fail(source, f"agents.{label}", "agent labels must match [a-z0-9-]+")
        agents[label] = _check_agent(source, f"agents.{label}", agent, check_agents)
        if check_agents:
            _check_action_kind(source, label, agents[label].algorithm, env_id, action_space)
    resolved = {k: v for k, v in raw.items() if k != "scales"}
    budget = _check_budget(source, raw["budget"])
    metrics = _check_metrics(source, raw.get("metrics"), env_id)
    for it in metrics.trajectory_iterations:
        if it >= budget.iterations:
            _fail(
                source,
                "metrics.trajectories.iterations",
                f"iteration {it} is past the budget's {budget.iterations} (counted from 0)",
            )
    seeds = _check_seeds(source, raw["seeds"])
    grid = _check_grid(source, raw.get("grid"), agents)
    return Protocol(
        name=name,
        description=description,
        env_id=env_id,
        env_kwargs=env_kwargs,
        agents=agents,
        seeds=seeds,
        budget=budget,
        metrics=metrics,
        grid=grid,
        source=resolved,
        tune=_check_tune(source, raw.get("tune"), agents, seeds, grid),
    )


def protocol_path(name_or_path: str) -> Path:
    """A built-in protocol's file, or the given path."""
    if name_or_path in builtin_names():
        return builtin_path(name_or_path)
    path = Path(name_or_path)
    if not path.is_file():
        builtins = ", ".join(builtin_names())
        raise ProtocolError(f"{name_or_path}: no such file or built-in protocol ({builtins})")
    return path


def load(name_or_path: str, scale: str | None = None) -> Protocol:
    """Load and validate a built-in protocol (by name) or a protocol file (by path)."""
    path = protocol_path(name_or_path)
    try:
        raw = yaml.safe_load(path.read_text())
    except yaml.YAMLError as error:
        raise ProtocolError(f"{path}: not valid YAML: {str(error).splitlines()[0]}") from error
    return parse(raw, str(path), scale)


def load_results_protocol(folder: Path) -> Protocol:
    """The resolved protocol of a results folder ``OUT/<protocol>``, to read its results.

    Its outside agents are not imported: plotting and reporting an outside agent's results
    need its files only, not its code.
    """
    folder = Path(folder)
    if not folder.is_dir():
        raise FileNotFoundError(f"{folder}: no such results folder")
    path = folder / "protocol.yaml"
    if not path.is_file():
        raise FileNotFoundError(
            f"{folder}: not a results folder (no protocol.yaml); pass DIR/<protocol>"
        )
    return parse(yaml.safe_load(path.read_text()), str(path), check_agents=False)
