import matplotlib.collections
import numpy as np
import pandas as pd
import pytest

from eval_protocols import plots, spec
from eval_protocols.cli import main
from eval_protocols.results import load_results
from eval_protocols.runner import run_protocol
from tests.eval_protocols.protocol_helpers import ONE_PROCESS


@pytest.fixture(scope="module")
def chain_results(tmp_path_factory):
    out = tmp_path_factory.mktemp("results")
    run_protocol(spec.load("fig2b-chain-n50", "quick"), out, progress=False)
    return out / "fig2b-chain-n50"


def bands(ax):
    return [c for c in ax.collections if isinstance(c, matplotlib.collections.PolyCollection)]


def test_ge_eval_plot_writes_png_and_pdf_for_each_figure(chain_results, capsys):
    assert main(["plot", str(chain_results)]) == 0
    printed = capsys.readouterr().out.split()
    assert sorted(p.rsplit("/", 1)[1] for p in printed) == [
        "curves.pdf",
        "curves.png",
        "interval-estimates.pdf",  # rliable's, as the quick scale has 2 runs per agent
        "interval-estimates.png",
        "performance-profile.pdf",
        "performance-profile.png",
    ]
    for name in ("curves.png", "curves.pdf", "interval-estimates.png", "performance-profile.png"):
        assert (chain_results / name).stat().st_size > 1000


def test_curves_draw_one_line_and_one_band_per_agent_with_the_papers_axes(chain_results):
    frame = load_results(chain_results)
    for phase in ("train", "eval"):
        ax = plots.curves(
            frame[frame["phase"] == phase], window=5, episodes_per_iteration=5, ax=None
        )
        assert ax.get_xlabel() == "iteration (5 episodes)"
        assert (
            ax.get_ylabel()
            == {
                "train": "return (window 5)",
                "eval": "greedy eval return\n(mean over eval episodes, 1 per iteration)",
            }[phase]
        )
        assert [line.get_label() for line in ax.get_lines()] == [
            "bdqn",
            "dqn",
            "ge",
            "ge-paper",
            "noisynet",
            "noisynet-ge",
        ]
        assert len(bands(ax)) == 6
        ax.figure.clf()


def test_palette_gives_an_algorithm_the_same_colour_in_every_figure():
    first = plots.palette(["ge", "dqn"])
    second = plots.palette(["dqn", "noisynet", "ge", "ge__rho=-1.0"])
    assert first["ge"] == second["ge"] and first["dqn"] == second["dqn"]
    grid = plots.palette(["ge__rho=-1.0", "ge__rho=-4.0", "dqn"])
    assert grid["ge__rho=-1.0"] != grid["ge__rho=-4.0"]


def test_visit_and_trajectory_figures_label_their_axes():
    visits = pd.DataFrame(
        [
            {"agent": a, "seed": s, "episode": e, "s1": 1, "s2": 1, "s3": int(a == "ge")}
            for a in ("ge", "dqn")
            for s in (0, 1)
            for e in range(3)
        ]
    )
    ax = plots.visit_frequency(visits, episodes=3)
    assert (ax.get_xlabel(), ax.get_ylabel()) == (
        "state index",
        "visit frequency (first 3 episodes)",
    )
    assert len(ax.get_lines()) == 2 and len(bands(ax)) == 2
    ge_line = [line for line in ax.get_lines() if line.get_label() == "ge"][0]
    assert list(ge_line.get_ydata()) == [1, 1, 1]
    ax.figure.clf()
    points = pd.DataFrame(
        {
            "agent": ["ge", "dqn"],
            "seed": [0, 0],
            "iteration": [9, 9],
            "obs_0": [-0.5, 0.1],
            "obs_1": [0.0, 0.01],
        }
    )
    ax = plots.trajectories(points, 9)
    assert (ax.get_xlabel(), ax.get_ylabel(), ax.get_title()) == (
        "position",
        "velocity",
        "iteration 9",  # as the CSVs count: from 0
    )
    assert len(ax.collections) == 2


def test_report_has_a_row_per_agent_and_lists_lucky_starts_apart(chain_results, capsys):
    assert main(["report", str(chain_results)]) == 0
    text = capsys.readouterr().out
    assert text.startswith("# fig2b-chain-n50")
    assert "| agent | runs | final windowed metric, mean [95% CI] | IQM [95% CI]" in text
    for agent in ("bdqn", "dqn", "ge", "ge-paper", "noisynet"):
        assert f"| {agent} |" in text


def _row(text: str, table: int, agent: str) -> list[str]:
    section = text.split("\n\n")[3 + 2 * table]
    line = next(li for li in section.splitlines() if li.startswith(f"| {agent} |"))
    return [cell.strip() for cell in line.strip("|").split("|")]


def test_report_covers_all_runs_first_then_the_runs_without_a_lucky_start(
    chain_results, tmp_path, capsys
):
    import json
    import shutil

    folder = tmp_path / "copy"
    shutil.copytree(chain_results, folder)
    for path in folder.glob("runs/*/seed-*.json"):  # ge's seed 0 alone starts lucky
        summary = json.loads(path.read_text())
        summary["initial_greedy_reaches"] = path.parent.name == "ge" and path.stem == "seed-0"
        path.write_text(json.dumps(summary))
    assert main(["report", str(folder)]) == 0
    text = capsys.readouterr().out
    assert "All finished runs (12)" in text and "Without the lucky starts (11 runs)" in text
    frame = load_results(folder)
    train = frame[(frame["phase"] == "train") & (frame["agent"] == "ge")]
    finals = {
        seed: run.sort_values("episode")["metric"].to_numpy()[-5:].mean()
        for seed, run in train.groupby("seed")
    }
    everything, plain = _row(text, 0, "ge"), _row(text, 1, "ge")
    assert everything[1] == "2 of 2 finished, 1 lucky" and plain[1] == "1"
    assert float(everything[2].split()[0]) == pytest.approx(
        np.mean(list(finals.values())), abs=1e-3
    )
    assert float(plain[2].split()[0]) == pytest.approx(finals[1], abs=1e-3)
    assert _row(text, 1, "dqn")[1] == "2"


def test_report_of_a_folder_without_results_is_a_one_line_error(tmp_path, capsys):
    assert main(["report", str(tmp_path)]) == 2
    assert "not a results folder" in capsys.readouterr().err


def test_visits_protocol_plots_figure_2d(tmp_path):
    run_protocol(spec.load("fig2d-visits-n128", "quick"), tmp_path, progress=False)
    folder = tmp_path / "fig2d-visits-n128"
    written = plots.plot_folder(folder, spec.load(str(folder / "protocol.yaml")))
    assert sorted(p.name for p in written) == [
        "curves.pdf",
        "curves.png",
        "interval-estimates.pdf",
        "interval-estimates.png",
        "performance-profile.pdf",
        "performance-profile.png",
        "visits.pdf",
        "visits.png",
    ]


def test_figure_4c_quick_writes_results_and_draws_the_episode_length_curves(tmp_path, capsys):
    name = "fig4c-sparse-invertedpendulum"
    argv = ["run", name, "--scale", "quick", "--out", str(tmp_path), *ONE_PROCESS, "--no-progress"]
    assert main(argv) == 0
    folder = tmp_path / name
    frame = load_results(folder)
    assert sorted(frame["agent"].unique()) == ["ddpg", "ddpg-ge", "ddpg-noisynet"]
    train = frame[frame["phase"] == "train"]
    assert (train["metric"] == train["length"]).all()  # the sparse pendulum's paper metric
    assert main(["plot", str(folder)]) == 0
    assert (folder / "curves.png").stat().st_size > 1000
    ax = plots.curves(train, window=3, episodes_per_iteration=3, ax=None)
    assert ax.get_ylabel() == "episode length (window 3)"
    assert [line.get_label() for line in ax.get_lines()] == ["ddpg", "ddpg-ge", "ddpg-noisynet"]
    ax.figure.clf()


def test_figure_5_quick_draws_both_sensitivity_panels_from_the_grid(tmp_path):
    name = "fig5-ge-hparams-sparse-cartpole"
    protocol = spec.load(name, "quick")
    run_protocol(protocol, tmp_path, progress=False)
    folder = tmp_path / name
    assert main(["plot", str(folder)]) == 0
    assert (folder / "sensitivity-ge.png").stat().st_size > 1000
    frame = load_results(folder)
    finals = plots.final_by_run(frame, window=3)
    points = {
        run.label: {"rho": run.config["rho"], "sigma": run.config["sigma"]}
        for run in protocol.runs()
    }
    assert sorted(finals) == sorted(points) and len(points) == 4
    for x, line in (("rho", "sigma"), ("sigma", "rho")):
        ax = plots.sensitivity(finals, points, x, line, ax=None)
        assert ax.get_xlabel() == x and len(ax.get_lines()) == 2 and len(bands(ax)) == 2
        for drawn in ax.get_lines():  # each point is the mean of its runs' final metrics
            value = float(drawn.get_label().split(" = ")[1])
            labels = {p[x]: label for label, p in points.items() if p[line] == value}
            expected = [finals[labels[v]].mean() for v in sorted(labels)]
            assert list(drawn.get_xdata()) == sorted(labels)
            assert list(drawn.get_ydata()) == pytest.approx(expected)
        ax.figure.clf()


@pytest.mark.parametrize("name", ["categorical-chain-n10", "categorical-sparse-cartpole"])
def test_the_categorical_protocols_quick_scales_run_plot_and_report_the_improvement(
    name, tmp_path, capsys
):
    argv = ["run", name, "--scale", "quick", "--out", str(tmp_path), *ONE_PROCESS, "--no-progress"]
    assert main(argv) == 0
    folder = tmp_path / name
    assert main(["plot", str(folder)]) == 0
    assert (folder / "curves.png").stat().st_size > 1000
    capsys.readouterr()
    assert main(["report", str(folder)]) == 0
    text = capsys.readouterr().out
    for agent in ("c51", "ge", "ge-categorical", "noisynet"):
        assert f"| {agent} |" in text
    assert "P(ge-categorical > ge) on the final windowed metric: " in text
