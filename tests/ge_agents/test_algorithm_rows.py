"""Each algorithm row owns its defaults and its facts, and every consumer reads them there."""

import dataclasses
import json
import math
import textwrap
from pathlib import Path

import gymnasium as gym
import matplotlib.colors
import pytest
import yaml

import ge_envs
from eval_protocols import plots, runner
from eval_protocols.cli import main as ge_eval
from eval_protocols.spec import parse
from ge_agents import ALGORITHMS, LearnerConfig, make_agent, resolve_config
from ge_agents.algorithms import GE_HOLD, PAPER_GE
from ge_agents.cli import main as ge_train

VALUE_LEARNERS = [n for n, a in ALGORITHMS.items() if not a.actor_critic]
ACTOR_CRITICS = [n for n, a in ALGORITHMS.items() if a.actor_critic]


@pytest.mark.parametrize("name", ALGORITHMS)
def test_every_row_has_a_step_cost_the_scheduler_reads(name, tmp_path):
    cost = ALGORITHMS[name].step_cost
    assert isinstance(cost, float) and math.isfinite(cost) and cost > 0
    env_id = "InvertedPendulum-v5" if name in ACTOR_CRITICS else "ChainMDP-v0"
    protocol = parse(
        yaml.safe_load(
            f"""
            name: cost
            description: one agent
            env: {{id: {env_id}}}
            agents: {{a: {{algorithm: {name}}}}}
            seeds: 4
            budget: {{iterations: 1, episodes_per_iteration: 1}}
            metrics: {{window: 1}}
            """
        ),
        "test",
    )
    (job,) = runner.plan(protocol, tmp_path)
    horizon = 19 if env_id == "ChainMDP-v0" else 1000
    assert runner.expected_cost(job) == pytest.approx(horizon * cost * math.sqrt(4))


@pytest.mark.parametrize("name", ALGORITHMS)
def test_every_row_has_a_colour_every_figure_uses(name):
    colour = ALGORITHMS[name].colour
    assert matplotlib.colors.is_color_like(colour)
    assert plots.palette([name])[name] == matplotlib.colors.to_rgb(colour)


@pytest.mark.parametrize("family", [VALUE_LEARNERS, ACTOR_CRITICS])
def test_algorithms_that_can_share_a_figure_have_distinct_colours(family):
    colours = [ALGORITHMS[name].colour for name in family]
    assert len(set(colours)) == len(colours)


def test_ge_paper_is_the_papers_algorithm_2_and_ge_holds_its_noise():
    paper = resolve_config("ge-paper")
    assert (paper.prior_scale, paper.sigma, paper.resample) == (None, 0.1, "step")
    assert PAPER_GE == {"prior_scale": None, "sigma": 0.1, "resample": "step"}
    assert resolve_config("ge").resample == GE_HOLD == 10
    assert resolve_config("ge").prior_scale == 3.0  # the package's own GE keeps its prior
    assert {n: resolve_config(n).resample for n in ("dqn", "noisynet", "bdqn")} == dict.fromkeys(
        ("dqn", "noisynet", "bdqn"), "step"
    )


def test_a_mapping_overrides_the_rows_defaults_and_a_whole_config_is_taken_as_it_is():
    assert resolve_config("ge-paper", {"sigma": 0.01}).sigma == 0.01
    assert resolve_config("ge-paper", {"learning_rate": 1e-4}).sigma == 0.1
    assert resolve_config("ge", {"resample": "step"}).resample == "step"
    assert resolve_config("ge", {"resample": None}).resample == 10  # older records' None
    whole = LearnerConfig(learning_rate=1e-4)
    assert resolve_config("ge-paper", whole).prior_scale == 3.0  # as given
    assert resolve_config("ge-paper", whole).resample == "step"  # None is the row's
    start = resolve_config("ge-paper").replace(learning_rate=1e-4)
    assert resolve_config("ge-paper", start) == start  # resolving twice changes nothing
    with pytest.raises(ValueError, match="algorithm must be one of"):
        resolve_config("gee")


def test_make_agent_builds_the_preset_and_its_file_says_so(tmp_path):
    from ge_agents import load_agent

    gym.register_envs(ge_envs)
    env = gym.make("ChainMDP-v0", n=5)
    agent = make_agent("ge-paper", env.observation_space, env.action_space, {"hidden_sizes": [8]})
    assert agent.config == resolve_config("ge-paper", {"hidden_sizes": [8]})
    agent.save(tmp_path / "agent.pt")
    loaded = load_agent(tmp_path / "agent.pt")
    assert loaded.algorithm.name == "ge-paper" and loaded.config == agent.config


TWO_GES = """
name: two-ges
description: the package's GE and the paper's
env: {id: ChainMDP-v0, kwargs: {n: 5}}
agents:
  ge: {algorithm: ge, config: {hidden_sizes: [8], learning_starts: 10}}
  ge-paper: {algorithm: ge-paper, config: {hidden_sizes: [8], learning_starts: 10}}
seeds: 1
budget: {iterations: 1, episodes_per_iteration: 1}
metrics: {window: 1}
"""


def test_ge_eval_records_the_config_that_ran_for_each_agent(tmp_path):
    path = tmp_path / "two-ges.yaml"
    path.write_text(textwrap.dedent(TWO_GES))
    assert ge_eval(["run", str(path), "--out", str(tmp_path), "--jobs", "1", "--no-progress"]) == 0
    runs = Path(tmp_path) / "two-ges" / "runs"
    ge = json.loads((runs / "ge" / "seed-0.json").read_text())["resolved_config"]
    paper = json.loads((runs / "ge-paper" / "seed-0.json").read_text())["resolved_config"]
    assert (ge["resample"], ge["prior_scale"], ge["sigma"]) == (10, 3.0, 0.01)
    assert (paper["resample"], paper["prior_scale"], paper["sigma"]) == ("step", None, 0.1)
    expected = resolve_config("ge-paper", {"hidden_sizes": [8], "learning_starts": 10})
    assert paper == json.loads(json.dumps(dataclasses.asdict(expected)))


@pytest.mark.parametrize(
    "algorithm, expected", [("ge", (10, 3.0, 0.01)), ("ge-paper", ("step", None, 0.1))]
)
def test_ge_train_records_the_config_that_ran_in_run_json(algorithm, expected, tmp_path):
    argv = [algorithm, "ChainMDP-v0", "--env-kwargs", "n=5", "--episodes", "1"]
    assert ge_train([*argv, "--out", str(tmp_path), "--no-progress"]) == 0
    config = json.loads((tmp_path / "run.json").read_text())["config"]
    assert (config["resample"], config["prior_scale"], config["sigma"]) == expected


def test_no_built_in_protocol_types_out_the_papers_ge():
    folder = Path(runner.__file__).parent / "protocols"
    for path in folder.glob("*.yaml"):
        for line in path.read_text().splitlines():
            code = line.split("#")[0]
            assert not ("prior_scale: null" in code and "resample: step" in code), (path, line)
