"""The rliable hand-off: score matrices from results folders, their checks, normalisation, plots."""

import gymnasium as gym
import numpy as np
import pandas as pd
import pytest

from eval_protocols import plots, spec
from eval_protocols.cli import main
from eval_protocols.metrics import (
    NORMALIZATION_BOUNDS,
    min_max_normalize,
    normalization_bounds,
    score_matrices,
)
from eval_protocols.results import write_results
from ge_envs.chain_mdp import RIGHT_END_REWARD, STEPS_IN_GOAL
from ge_envs.sparse import SPARSE_TASKS
from tests.eval_protocols.protocol_helpers import chain, tiny_protocol

CHAIN = chain(5)


def fake_protocol(name, env):
    """The protocol text of a fake results folder: ge and dqn at their defaults, 3 seeds."""
    return tiny_protocol(
        name=name,
        description=f"a fake {name} for tests",
        env=env,
        agents={"ge": {"algorithm": "ge"}, "dqn": {"algorithm": "dqn"}},
        seeds=3,
        budget={"iterations": 2, "episodes_per_iteration": 2},
        metrics={"window": 2},
        scales=None,
    )


def write_folder(out, name, runs, env=CHAIN, env_id="ChainMDP-v0"):
    """A results folder OUT/<name> without training: runs = {agent: [per-episode metrics]}."""
    folder = out / name
    folder.mkdir(parents=True)
    (folder / "protocol.yaml").write_text(fake_protocol(name, env))
    for agent, per_seed in runs.items():
        (folder / "runs" / agent).mkdir(parents=True)
        for seed, values in enumerate(per_seed):
            rows = [
                {
                    "protocol": name,
                    "env_id": env_id,
                    "agent": agent,
                    "algorithm": agent,
                    "seed": seed,
                    "episode": episode,
                    "iteration": episode // 2,
                    "return": value,
                    "metric": value,
                    "length": 14,
                    "env_steps": 14 * (episode + 1),
                    "wall_s": "",
                    "phase": "train",
                }
                for episode, value in enumerate(values)
            ]
            write_results(folder / "runs" / agent / f"seed-{seed}.csv", rows)
    return folder


# Final windowed metric (window 2 = the protocol's): ge 3, 5, 7; dqn 0.5, 1, 1.5.
GE = [[0, 0, 2, 4], [0, 0, 4, 6], [0, 0, 6, 8]]
DQN = [[0, 0, 0, 1], [0, 0, 1, 1], [0, 0, 1, 2]]


def test_score_matrices_accepts_a_results_folder_as_path_or_string(tmp_path):
    folder = write_folder(tmp_path, "chain-a", {"ge": GE, "dqn": DQN})
    for given in (folder, str(folder), [folder]):
        matrices = score_matrices(given)  # the window comes from the folder's protocol.yaml
        assert list(matrices) == ["dqn", "ge"]
        np.testing.assert_array_equal(matrices["ge"], [[3], [5], [7]])
        np.testing.assert_array_equal(matrices["dqn"], [[0.5], [1], [1.5]])
    np.testing.assert_array_equal(score_matrices(folder, window=1)["ge"], [[4], [6], [8]])


def test_score_matrices_takes_several_folders_an_out_folder_and_frames(tmp_path):
    from eval_protocols.results import load_results

    a = write_folder(tmp_path, "chain-a", {"ge": GE, "dqn": DQN})
    b = write_folder(tmp_path, "chain-b", {"ge": DQN, "dqn": GE})
    expected = {"dqn": [[0.5, 3], [1, 5], [1.5, 7]], "ge": [[3, 0.5], [5, 1], [7, 1.5]]}
    for given in ([a, b], tmp_path, [load_results(a), b]):  # OUT: its protocols, by name
        matrices = score_matrices(given, window=2)
        for agent, matrix in expected.items():
            np.testing.assert_array_equal(matrices[agent], matrix)
    frames = [load_results(a), load_results(b)]
    assert score_matrices(frames, 2).keys() == expected.keys()  # today's callers: frames, window


def test_a_folder_without_results_is_a_file_not_found_error(tmp_path):
    with pytest.raises(FileNotFoundError, match="not a results folder"):
        score_matrices(tmp_path)


def test_an_agent_missing_from_a_task_is_one_line_naming_agent_and_task(tmp_path):
    a = write_folder(tmp_path, "chain-a", {"ge": GE, "dqn": DQN})
    b = write_folder(tmp_path, "chain-b", {"ge": GE})
    with pytest.raises(ValueError) as error:
        score_matrices([a, b])
    message = str(error.value)
    assert "\n" not in message
    assert message.startswith("agent 'dqn' has no runs on task 'chain-b'")
    assert "it has runs on 'chain-a'" in message


def test_unequal_run_counts_are_one_line_naming_agent_tasks_and_counts(tmp_path):
    a = write_folder(tmp_path, "chain-a", {"ge": GE, "dqn": DQN})
    b = write_folder(tmp_path, "chain-b", {"ge": GE[:2], "dqn": DQN})
    with pytest.raises(ValueError) as error:
        score_matrices([a, b])
    message = str(error.value)
    assert "\n" not in message
    assert message.startswith("agent 'ge' has 3 runs on task 'chain-a' but 2 on task 'chain-b'")


def test_unequal_counts_between_agents_are_allowed_unless_same_runs(tmp_path):
    folder = write_folder(tmp_path, "chain-a", {"ge": GE, "dqn": DQN[:2]})
    matrices = score_matrices(folder)  # rliable bootstraps each agent on its own
    assert matrices["ge"].shape == (3, 1) and matrices["dqn"].shape == (2, 1)
    with pytest.raises(ValueError) as error:
        score_matrices(folder, same_runs=True)
    assert str(error.value).startswith(
        "task 'chain-a': agent 'ge' has 3 runs but agent 'dqn' has 2"
    )


def test_normalisation_maps_each_task_by_its_bounds(tmp_path):
    chain = write_folder(tmp_path, "chain-a", {"ge": GE, "dqn": DQN})
    acrobot = write_folder(
        tmp_path,
        "acrobot",
        {"ge": [[-60, -60, -30, -10]] * 3, "dqn": [[-60] * 4] * 3},
        env={"id": "SparseAcrobot-v0", "kwargs": {"max_episode_steps": 60}},
        env_id="SparseAcrobot-v0",
    )
    matrices = score_matrices([chain, acrobot], normalize=True)
    # The chain's return over [0, 11]; Acrobot's minus length over [-T, 0] with T = 60 here.
    np.testing.assert_allclose(matrices["ge"][:, 0], np.array([3, 5, 7]) / 11)
    np.testing.assert_allclose(matrices["ge"][:, 1], [(60 - 20) / 60] * 3)
    np.testing.assert_allclose(matrices["dqn"][:, 1], [0, 0, 0])
    chosen = score_matrices([chain, acrobot], normalize={"chain-a": (1, 9)})
    np.testing.assert_allclose(chosen["ge"][:, 0], (np.array([3, 5, 7]) - 1) / 8)
    np.testing.assert_allclose(chosen["ge"][:, 1], matrices["ge"][:, 1])  # the default
    by_env = score_matrices(chain, normalize={"ChainMDP-v0": (0, 10)})
    np.testing.assert_allclose(by_env["dqn"][:, 0], [0.05, 0.1, 0.15])
    with pytest.raises(ValueError, match=r"task 'chain-a'.*high > low"):
        score_matrices(chain, normalize={"chain-a": (1, 1)})


def test_a_task_without_default_bounds_asks_for_them(tmp_path):
    frame = pd.DataFrame(
        {
            "protocol": "bandit",
            "env_id": "GaussianBandit-v0",
            "agent": "ge",
            "seed": [0, 1],
            "episode": 0,
            "metric": [0.3, 0.7],
            "phase": "train",
        }
    )
    with pytest.raises(ValueError, match=r"task 'bandit' .*normalize=\{'bandit': \(low, high\)\}"):
        score_matrices([frame], 1, normalize=True)
    np.testing.assert_allclose(
        score_matrices(frame, 1, normalize={"bandit": (-1, 1)})["ge"], [[0.65], [0.85]]
    )
    with pytest.raises(ValueError, match="pass window="):
        score_matrices(frame)


def test_default_bounds_follow_the_tasks_definitions():
    assert normalization_bounds("ChainMDP-v0", {"n": 100}) == (
        0.0,
        STEPS_IN_GOAL * RIGHT_END_REWARD,
    )
    for env_id, (low, high) in {
        "SparseCartPole-v0": (0.0, 500.0),
        "ge_envs:SparseMountainCar-v0": (0.0, 1.0),
        "SparseAcrobot-v0": (-500.0, 0.0),
        "SparseInvertedPendulum-v0": (0.0, 1000.0),
    }.items():
        assert normalization_bounds(env_id) == (low, high)
    name = "SparseCartPole-v0"
    assert normalization_bounds(name)[1] == gym.spec(SPARSE_TASKS[name].base_id).max_episode_steps
    assert normalization_bounds(name, {"max_episode_steps": 60}) == (0.0, 60.0)
    assert normalization_bounds("GaussianBandit-v0") is None
    assert set(NORMALIZATION_BOUNDS) <= {"ChainMDP-v0", *SPARSE_TASKS}
    np.testing.assert_allclose(min_max_normalize([[-500, -250, 0]], -500, 0), [[0, 0.5, 1]])


def test_ge_eval_plot_adds_rliables_interval_estimates_and_performance_profile(tmp_path, capsys):
    folder = write_folder(tmp_path, "chain-a", {"ge": GE, "dqn": DQN})
    assert main(["plot", str(folder)]) == 0
    printed = sorted(p.rsplit("/", 1)[1] for p in capsys.readouterr().out.split())
    assert printed == [
        "curves.pdf",
        "curves.png",
        "interval-estimates.pdf",
        "interval-estimates.png",
        "performance-profile.pdf",
        "performance-profile.png",
    ]
    for name in ("interval-estimates.png", "performance-profile.png"):
        assert (folder / name).stat().st_size > 1000


def test_the_rliable_figures_need_two_runs_per_agent(tmp_path):
    folder = write_folder(tmp_path, "chain-a", {"ge": GE[:1], "dqn": DQN[:1]})
    written = plots.plot_folder(folder, spec.load(str(folder / "protocol.yaml")))
    assert sorted(p.name for p in written) == ["curves.pdf", "curves.png"]


def test_rliable_figures_draw_each_agent_with_its_palette_colour():
    matrices = {"ge": np.array([[0.2], [0.6], [0.9]]), "dqn": np.array([[0.0], [0.1], [0.3]])}
    colours = plots.palette(matrices)
    fig = plots.interval_estimates(matrices, normalized=True, xlabel="x", reps=200)
    titles = [ax.get_title() for ax in fig.axes]
    assert titles == ["Median", "IQM", "Mean", "Optimality Gap"]
    assert [t.get_text() for t in fig.axes[0].get_yticklabels()] == ["dqn", "ge"]
    fig.clf()
    fig = plots.interval_estimates(matrices, normalized=False, xlabel="x", reps=200)
    assert [ax.get_title() for ax in fig.axes] == ["Median", "IQM", "Mean"]
    fig.clf()
    taus = np.linspace(0, 1, 11)
    ax = plots.performance_profile(matrices, taus, xlabel="tau", reps=200, ax=None)
    lines = {line.get_label(): line for line in ax.get_lines()}
    assert sorted(lines) == ["dqn", "ge"] and lines["ge"].get_color() == colours["ge"]
    np.testing.assert_allclose(
        lines["ge"].get_ydata(), [np.mean(matrices["ge"] > t) for t in taus]
    )
    ax.figure.clf()
