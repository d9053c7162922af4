import subprocess
import sys

import pytest
import yaml

from eval_protocols import spec
from eval_protocols.cli import main
from tests.eval_protocols.protocol_helpers import TINY, tiny_protocol


@pytest.mark.parametrize("name", spec.builtin_names())
def test_every_shipped_protocol_validates_at_every_scale(name):
    protocol = spec.load(name)
    assert protocol.name == name and protocol.description
    scales = yaml.safe_load(spec.protocol_path(name).read_text())["scales"]
    assert "quick" in scales
    for scale in scales:
        spec.load(name, scale)


def test_the_paper_figures_are_all_shipped():
    assert spec.builtin_names() == [
        "categorical-chain-n10",
        "categorical-chain-n100",
        "categorical-chain-n50",
        "categorical-sparse-acrobot",
        "categorical-sparse-cartpole",
        "categorical-sparse-mountaincar",
        "demo-chain-n100",
        "fig2a-chain-n10",
        "fig2b-chain-n50",
        "fig2c-chain-n100",
        "fig2d-visits-n128",
        "fig3a-sparse-cartpole",
        "fig3a-tuned-sparse-cartpole",
        "fig3b-sparse-mountaincar",
        "fig3b-tuned-sparse-mountaincar",
        "fig3c-sparse-acrobot",
        "fig3c-tuned-sparse-acrobot",
        "fig3d-mountaincar-visits",
        "fig4a-invertedpendulum",
        "fig4b-inverteddoublependulum",
        "fig4c-sparse-invertedpendulum",
        "fig4d-sparse-inverteddoublependulum",
        "fig5-ge-hparams-sparse-cartpole",
        "ge-hidden-prior-sparse-acrobot",
        "ge-needs-sparse-acrobot",
        "ge-needs-sparse-cartpole",
        "ge-needs-sparse-mountaincar",
    ]


def test_scale_and_grid_are_resolved(write_protocol):
    text = tiny_protocol(grid={"ge": {"rho": [-1.0, -4.0], "sigma": [0.1]}})
    protocol = spec.load(str(write_protocol(text)), scale="quick")
    assert protocol.seeds == (0, 1)
    labels = [run.label for run in protocol.runs()]
    assert labels == ["ge__rho=-1.0,sigma=0.1", "ge__rho=-4.0,sigma=0.1", "dqn"]
    assert protocol.runs()[0].config == {
        "hidden_sizes": [16],
        "learning_starts": 20,
        "rho": -1.0,
        "sigma": 0.1,
    }


MALFORMED = [
    ("unknown key", TINY + "colour: blue\n", r"colour: unknown key; allowed keys: \['name'"),
    (
        "nested unknown key",
        TINY.replace("eval_episodes: 1", "eval_episodes: 1, epochs: 3"),
        "budget.epochs: unknown key",
    ),
    (
        "wrong type",
        TINY.replace("iterations: 2", "iterations: two"),
        "budget.iterations: must be an integer >= 1, got 'two'",
    ),
    (
        "bad name",
        TINY.replace("name: tiny-chain", "name: Tiny_Chain"),
        r"name: must match \[a-z0-9-\]\+",
    ),
    (
        "unknown algorithm",
        TINY.replace("algorithm: dqn", "algorithm: c52"),
        "agents.dqn.algorithm: unknown algorithm 'c52'; allowed",
    ),
    ("unknown env", TINY.replace("ChainMDP-v0", "Chain-v9"), "env.id: unknown env ID 'Chain-v9'"),
    (
        "continuous-action algorithm on a discrete env",
        TINY.replace("algorithm: dqn", "algorithm: ddpg"),
        "agents.dqn.algorithm: 'ddpg' cannot act in ChainMDP-v0, whose actions are discrete; "
        r"allowed: \['dqn'",
    ),
    (
        "discrete-action algorithm on a continuous env",
        TINY.replace("ChainMDP-v0, kwargs: {n: 5}", "InvertedPendulum-v5"),
        "agents.ge.algorithm: 'ge' cannot act in InvertedPendulum-v5, whose actions are "
        r"continuous; allowed: \['ddpg'",
    ),
    (
        "empty agents",
        TINY.split("agents:")[0] + "agents: {}\nseeds: 3\nbudget: {iterations: 2}\n",
        "agents: must map at least one agent",
    ),
    (
        "negative seeds",
        TINY.replace("seeds: 3", "seeds: [0, -1]"),
        r"seeds\[1\]: must be an integer >= 0, got -1",
    ),
    (
        "bad grid",
        TINY + "grid:\n  ge: {rho: -1.0}\n",
        "grid.ge.rho: must be a non-empty list of values",
    ),
    ("grid of an unknown agent", TINY + "grid:\n  c51: {rho: [-1.0]}\n", "grid.c51: unknown key"),
    (
        "unknown config field",
        TINY.replace("learning_starts: 20}", "learning_starts: 20, lr: 1}"),
        "agents.ge.config: unknown config field 'lr'",
    ),
    ("bad env kwargs", TINY.replace("n: 5", "n: 2"), "env.kwargs: n must be an integer >= 3"),
    ("missing key", TINY.replace("seeds: 3\n", ""), "seeds: required key is missing"),
    ("unknown scale", TINY, "scales: unknown scale 'huge'"),
    ("not yaml", "name: [unclosed\n", "not valid YAML"),
    (
        "typo in a scale",
        TINY.replace("quick: {seeds: 2}", "quick: {seedz: 2}"),
        "scales.quick applied: seedz: unknown key",
    ),
    (
        "bad value in a scale",
        TINY.replace("quick: {seeds: 2}", "quick: {budget: {iterations: 0}}"),
        "scales.quick applied: budget.iterations: must be an integer >= 1",
    ),
    (
        "tuning seeds that are also reported",
        TINY
        + "tune:\n  seeds: [10, 11]\n  grid:\n    ge: {rho: [-1.0, -4.0]}\n".replace(
            "[10, 11]", "[2, 7]"
        ),
        r"tune.seeds: must be disjoint from seeds; both have \[2\]",
    ),
    (
        "tuning an unknown agent",
        TINY
        + "tune:\n  seeds: [10, 11]\n  grid:\n    ge: {rho: [-1.0, -4.0]}\n".replace(
            "ge:", "c51:"
        ),
        "tune.grid.c51: unknown key",
    ),
    (
        "an empty tuning grid",
        TINY + "tune:\n  seeds: [10]\n  grid: {}\n",
        "tune.grid: must map at least one agent label to its grid",
    ),
    (
        "an unknown config field in the tuning grid",
        TINY
        + "tune:\n  seeds: [10, 11]\n  grid:\n    ge: {rho: [-1.0, -4.0]}\n".replace(
            "rho:", "rh0:"
        ),
        "tune.grid.ge.rh0.config: unknown config field 'rh0'",
    ),
    (
        "an unknown selection rule",
        TINY
        + "tune:\n  seeds: [10, 11]\n  grid:\n    ge: {rho: [-1.0, -4.0]}\n"
        + "  select: best\n",
        "tune.select: unknown rule 'best'",
    ),
    (
        "an agent both tuned and gridded",
        TINY
        + "grid:\n  ge: {sigma: [0.1]}\n"
        + "tune:\n  seeds: [10, 11]\n  grid:\n    ge: {rho: [-1.0, -4.0]}\n",
        "tune.grid.ge: this agent also has a grid",
    ),
    (
        "repeated grid value",
        TINY + "grid:\n  ge: {rho: [-1.0, -1.0]}\n",
        "grid.ge.rho: repeats a value",
    ),
]


@pytest.mark.parametrize("case, text, message", MALFORMED, ids=[m[0] for m in MALFORMED])
def test_a_malformed_protocol_gives_one_line_naming_file_and_key(
    case, text, message, write_protocol, capsys, tmp_path
):
    path = write_protocol(text)
    scale = ["--scale", "huge"] if case == "unknown scale" else []
    assert main(["run", str(path), "--out", str(tmp_path / "out"), *scale, "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Traceback" not in err
    assert str(path) in err
    assert __import__("re").search(message, err), err
    assert not (tmp_path / "out").exists()  # nothing ran


def test_cli_errors_have_no_traceback_in_a_fresh_process(write_protocol, tmp_path):
    path = write_protocol(TINY.replace("algorithm: dqn", "algorithm: c52"))
    result = subprocess.run(
        [sys.executable, "-m", "eval_protocols.cli", "run", str(path)],
        capture_output=True,
        text=True,
    )
    assert result.returncode == 2
    assert result.stderr.count("\n") == 1 and "Traceback" not in result.stderr


@pytest.mark.parametrize("command", ["list", "run", "plot", "report"])
def test_every_command_has_help(command, capsys):
    with pytest.raises(SystemExit) as exit_:
        main([command, "--help"])
    assert exit_.value.code == 0 and "usage: ge-eval" in capsys.readouterr().out


def test_list_prints_one_line_per_builtin_protocol(capsys):
    assert main(["list"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert [line.split()[0] for line in lines] == spec.builtin_names()


def test_a_mistake_in_the_file_itself_is_not_blamed_on_the_scale_applied(write_protocol, capsys):
    path = write_protocol(TINY.replace("seeds: 3", "seeds: three"))
    assert main(["run", str(path), "--scale", "quick", "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert "seeds: must be a count >= 1" in err and "scales.quick applied" not in err


def test_a_mistake_in_the_file_is_named_as_the_files_when_no_scale_is_asked_for(write_protocol):
    path = write_protocol(TINY.replace("iterations: 2", "iterations: 0"))
    with pytest.raises(spec.ProtocolError) as error:
        spec.load(str(path))  # the quick scale leaves iterations as the file has them
    assert "budget.iterations: must be an integer >= 1" in str(error.value)
    assert "scales.quick applied" not in str(error.value)
