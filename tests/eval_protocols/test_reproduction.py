"""The reproduction report: its generated tables and figures are recomputed from reference files."""

import dataclasses
import re
import shutil
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from eval_protocols import reproduction, spec
from eval_protocols.cli import main
from eval_protocols.plots import folder_figures, plt
from eval_protocols.reference import Reference, load_reference
from eval_protocols.results import load_results, load_sidecars
from tests.eval_protocols.protocol_helpers import ONE_PROCESS, tiny_protocol

ROOT = Path(__file__).resolve().parents[2]
REPORT = """# A report

Hand-written text around the generated blocks.

<!-- reproduce: chain fig2a-chain-n10 ours=ge-paper -->
<!-- /reproduce -->

<!-- reproduce: cost fig2a-chain-n10 -->
<!-- /reproduce -->

<!-- reproduce: figure fig2a-chain-n10 figures/fig2a.png -->
<!-- /reproduce -->
"""


def test_the_repository_report_matches_its_shipped_reference_files():
    assert reproduction.check(ROOT / "REPRODUCTION.md") == []


def test_make_reproduce_reruns_every_protocol_the_report_reports():
    makefile = (ROOT / "Makefile").read_text()
    listed = re.search(r"^REPRODUCED := (.*?)\n\n", makefile, re.M | re.S).group(1)
    reported = reproduction.reported_protocols((ROOT / "REPRODUCTION.md").read_text())
    assert reported == set(listed.replace("\\\n", " ").split())


@pytest.fixture(scope="module")
def written(tmp_path_factory):
    """A small report of the shipped fig2a references, its blocks written."""
    path = tmp_path_factory.mktemp("report") / "REPORT.md"
    path.write_text(REPORT)
    assert reproduction.write(path) == 3
    return path


def copy_of(written, tmp_path) -> Path:
    shutil.copytree(written.parent, tmp_path / "copy")
    return tmp_path / "copy" / written.name


def test_written_blocks_pass_the_check_and_keep_the_text_around_them(written, capsys):
    text = written.read_text()
    assert text.startswith("# A report\n\nHand-written text around the generated blocks.\n")
    assert "| `ge-paper` | 20 |" in text and "| `noisynet-ge` | 20 |" in text
    assert "![the figure of this section](figures/fig2a.png)" in text
    assert main(["reproduction", str(written)]) == 0  # reproduction.check finds nothing
    assert "every generated table and figure matches" in capsys.readouterr().out


def test_a_number_changed_by_hand_fails_the_check_naming_its_block(written, tmp_path, capsys):
    path = copy_of(written, tmp_path)
    text = path.read_text()
    row = next(line for line in text.splitlines() if line.startswith("| `dqn` |"))
    changed = row.replace("| 20 |", "| 21 |", 1)
    path.write_text(text.replace(row, changed))
    line = text[: text.index("<!-- reproduce: chain")].count("\n") + 1
    assert reproduction.check(path) == [
        f"REPORT.md line {line}: 'chain fig2a-chain-n10 ours=ge-paper' differs from its files"
    ]
    assert main(["reproduction", str(path)]) == 1
    assert "--write recomputes them" in capsys.readouterr().err


def test_a_figure_of_other_numbers_fails_the_check(written, tmp_path):
    path = copy_of(written, tmp_path)
    other = path.parent / "other.md"
    other.write_text(
        "<!-- reproduce: figure fig2b-chain-n50 figures/fig2a.png -->\n<!-- /reproduce -->\n"
    )
    reproduction.write(other)  # draws fig2b's curves over fig2a's PNG
    (problem,) = reproduction.check(path)
    assert problem.endswith(
        "figures/fig2a.png is missing or plots other numbers than fig2a-chain-n10's files"
    )


@pytest.mark.parametrize("spec_", ["curves fig2a-chain-n10", "chain fig2a-chain-n10"])
def test_a_block_of_an_unknown_kind_or_form_names_the_kinds(spec_, tmp_path):
    path = tmp_path / "REPORT.md"
    path.write_text(f"<!-- reproduce: {spec_} -->\n<!-- /reproduce -->\n")
    with pytest.raises(ValueError) as error:
        reproduction.check(path)
    assert str(error.value).startswith(f"line 1: unknown block '{spec_}'; the kinds: ")
    assert "visits PROTOCOL ours=LABEL; scores PROTOCOL ours=LABEL[,LABEL]; grid PROTOCOL" in str(
        error.value
    )


VERDICTS = """# A report

<!-- reproduce: verdicts -->
<!-- /reproduce -->

## Chain MDP, N = 10 (Figure 2a)

<!-- reproduce: cost fig2a-chain-n10 -->
<!-- /reproduce -->

**Partly reproduced.** Text.

## Beyond the paper: a section without a verdict

Text with **bold words** inside a paragraph.

## Figure 5: GE's sensitivity to rho and sigma (Sparse CartPole)

**Reproduced, with a
condition.** Text.  <!-- a verdict wrapped over two lines: one table row -->

## Chain MDP, N = 10 (Figure 2a)

**Reproduced.** A second section of one title.
"""


def test_a_verdicts_block_links_each_sections_verdict_and_names_the_figures_not_reported(tmp_path):
    path = tmp_path / "REPORT.md"
    path.write_text(VERDICTS)
    reproduction.write(path)
    block = reproduction.blocks(path.read_text())[0].body.splitlines()
    assert block[:5] == [
        "| section | verdict |",
        "|---|---|",
        "| [Chain MDP, N = 10 (Figure 2a)](#chain-mdp-n--10-figure-2a) | Partly reproduced |",
        "| [Figure 5: GE's sensitivity to rho and sigma (Sparse CartPole)]"
        "(#figure-5-ges-sensitivity-to-rho-and-sigma-sparse-cartpole) | Reproduced, with a "
        "condition |",
        "| [Chain MDP, N = 10 (Figure 2a)](#chain-mdp-n--10-figure-2a-1) | Reproduced |",
    ]
    pending = block[-1].removeprefix(
        "Protocols of the paper's figures that this report does not cover yet: "
    )
    assert "`fig2b-chain-n50`" in pending and "`fig2a-chain-n10`" not in pending
    assert reproduction.check(path) == []
    path.write_text(path.read_text().replace("**Partly reproduced.**", "**Reproduced.**"))
    assert reproduction.check(path) == ["REPORT.md line 3: 'verdicts' differs from its files"]


def test_lines_of_a_fenced_code_block_are_not_headings():
    fenced = VERDICTS.replace(
        "Text with **bold words**",
        "````md\n```sh\n## a shell comment, not a heading\n```\n\n**Not a verdict.**\n````\n\n"
        "Text with **bold words**",
    )
    assert reproduction.verdicts_table(fenced) == reproduction.verdicts_table(VERDICTS)
    assert list(reproduction.anchors(fenced).values()) == list(
        reproduction.anchors(VERDICTS).values()
    )


def test_the_verdicts_block_names_the_agents_of_a_pending_protocol_that_already_ship(
    tmp_path, monkeypatch
):
    shipped = {"fig3a-sparse-cartpole": ["dqn", "ge"], "fig4a-invertedpendulum": ["ddpg"]}
    shipped["fig4c-sparse-invertedpendulum"] = ["ddpg", "ddpg-ge", "ddpg-noisynet"]
    grid = [run.label for run in spec.load("fig5-ge-hparams-sparse-cartpole").runs()]
    shipped["fig5-ge-hparams-sparse-cartpole"] = grid  # a grid agent: a file per point
    shipped["fig2d-visits-n128"] = ["dqn"]
    monkeypatch.setattr(reproduction, "shipped_labels", lambda name: shipped.get(name, []))
    pending = reproduction.verdicts_table(VERDICTS).splitlines()[-1]
    assert (
        "`fig3a-sparse-cartpole` (the reference files of `ge`, `dqn` ship; `ge-paper`, "
        "`noisynet`, `bdqn` to run), `fig3a-tuned-sparse-cartpole`, " in pending
    )
    assert (
        "`fig4a-invertedpendulum` (the reference files of `ddpg` ship; `ddpg-ge`, "
        "`ddpg-noisynet` to run)" in pending
    )
    assert "`fig4c-sparse-invertedpendulum` (every agent's reference files ship)" in pending
    assert "`fig5-ge-hparams-sparse-cartpole` (every agent's reference files ship)" in pending
    assert "`fig2d-visits-n128` (the reference files of `dqn` ship; `ge-paper` to run)" in pending


def made_up_reference(frame: pd.DataFrame, lucky: set, visits=None) -> Reference:
    summaries = {
        (a, int(s)): {"initial_greedy_reaches": (a, s) in lucky}
        for a, s in frame[["agent", "seed"]].drop_duplicates().itertuples(index=False)
    }
    return Reference("made-up", {}, frame.assign(phase="train"), summaries, visits)


def test_a_widths_table_gives_each_layers_final_width_over_the_runs_that_logged_one():
    frame = pd.DataFrame(
        [
            {"agent": a, "seed": s, "episode": 0, "metric": 0.0}
            for a in ("ge", "dqn")
            for s in (0, 1)
        ]
    )
    widths = pd.DataFrame(
        [
            {
                "agent": "ge",
                "seed": s,
                "sigma_theta_0": 0.01,
                "sigma_theta_1": w,
                "sigma_theta_2": 2.0,
            }
            | {"sigma_theta_max": 10 * w}
            for s, w in ((0, 0.5), (1, 1.5))
        ]
    )
    reference = made_up_reference(frame, set())
    reference = Reference("made-up", {}, reference.frame, reference.summaries, None, widths)
    table = reproduction.widths_table(reference, spec.load("fig3c-sparse-acrobot"))
    header, _, *rows = table.splitlines()
    assert header.split(" | ")[2:] == [
        "hidden layer 1: mean sigma_theta [95% CI]",
        "hidden layer 2: mean sigma_theta [95% CI]",
        "output layer: mean sigma_theta [95% CI]",
        "largest sigma_theta, mean [95% CI] |",
    ]
    (row,) = rows  # dqn logged none
    cells = row.split(" | ")
    assert cells[:2] == ["| `ge`", "2"]
    assert cells[2].startswith("0.010 [") and cells[3].startswith("1.000 [0.500, ")
    assert cells[5].startswith("10.000 [")
    dead = widths.assign(dead_units_0=[0.25, 0.75], dead_units_1=[0.5, 0.5])
    reference = Reference("made-up", {}, reference.frame, reference.summaries, None, dead)
    header, _, row = reproduction.dead_units_table(
        reference, spec.load("fig3c-sparse-acrobot")
    ).splitlines()
    assert header.split(" | ")[2:] == [
        "hidden layer 1: share of dead units [95% CI]",
        "hidden layer 2: share of dead units [95% CI] |",
    ]
    assert row.startswith("| `ge` | 2 | 0.500 [0.250, 0.750] | 0.500 [0.500, 0.500] |")
    with pytest.raises(ValueError, match="no run of its reference files logged widths"):
        reproduction.widths_table(
            made_up_reference(frame, set()), spec.load("fig3c-sparse-acrobot")
        )


def test_a_widths_or_dead_units_table_refuses_agents_of_different_depths():
    agents = ("ge", "noisynet")
    frame = pd.DataFrame([{"agent": a, "seed": 0, "episode": 0, "metric": 0.0} for a in agents])
    logged = pd.DataFrame(  # ge: two hidden layers and the output; noisynet: one hidden layer
        [
            {"agent": "ge", "seed": 0, "sigma_theta_0": 0.01, "sigma_theta_1": 0.02}
            | {"sigma_theta_2": 0.03, "dead_units_0": 0.5, "dead_units_1": 0.5},
            {"agent": "noisynet", "seed": 0, "sigma_theta_0": 0.01, "sigma_theta_1": 0.02}
            | {"dead_units_0": 0.5},
        ]
    )
    made_up = made_up_reference(frame, set())
    reference = Reference("made-up", {}, made_up.frame, made_up.summaries, None, logged)
    protocol = spec.load("fig3c-sparse-acrobot")
    with pytest.raises(ValueError, match=r"widths of different numbers of layers \(ge: 3; no"):
        reproduction.widths_table(reference, protocol)
    with pytest.raises(ValueError, match=r"dead units of different numbers of layers \(ge: 2;"):
        reproduction.dead_units_table(reference, protocol)


def test_a_chain_table_counts_lucky_starts_apart_and_compares_on_seeds_neither_was_lucky_on():
    curves = {  # agent -> per seed, 60 episodes of return: seed 0 is a lucky start for both
        "ge-paper": [[11.0] * 60, [0.0] * 30 + [11.0] * 30, [0.0] * 60],
        "dqn": [[11.0] * 60, [0.5] * 60, [0.0] * 10 + [11.0] * 50],
    }
    frame = pd.DataFrame(
        [
            {"agent": agent, "seed": seed, "episode": e, "metric": m}
            for agent, runs in curves.items()
            for seed, run in enumerate(runs)
            for e, m in enumerate(run)
        ]
    )
    reference = made_up_reference(frame, {("ge-paper", 0), ("dqn", 0)})
    table = reproduction.chain_table(reference, spec.load("fig2a-chain-n10"), "ge-paper")
    rows = {line.split(" | ")[0]: line.split(" | ")[1:] for line in table.splitlines()[2:]}
    # runs, lucky, solved of the others, median episode whose window of 20 first reaches 10
    # (19 of 20 episodes at 11 make 10.45), final windowed return over the two others
    assert rows["| `ge-paper`"][:5] == ["3", "1", "1/2", "48", "5.50 [0.00, 11.00]"]
    assert rows["| `dqn`"][:4] == ["3", "1", "1/2", "28"]
    # seeds 1 and 2: 11 > 0.5, 11 = 11 (a half), 0 < 0.5, 0 < 11
    assert rows["| `dqn`"][6].startswith("0.38 [") and rows["| `dqn`"][6].endswith(", 2 seeds |")
    with pytest.raises(ValueError, match="ours=mine: not an agent of fig2a-chain-n10"):
        reproduction.chain_table(reference, spec.load("fig2a-chain-n10"), "mine")


def test_a_scores_table_has_a_p_column_per_ours_over_the_seeds_both_ran():
    curves = {  # agent -> per seed, 20 episodes of goal rate; dqn ran a third seed
        "ge": [[0.0] * 10 + [1.0] * 20, [0.0] * 30],
        "ge-paper": [[0.0] * 20, [0.0] * 20],
        "dqn": [[0.5] * 20, [0.5] * 20, [1.0] * 20],
    }
    frame = pd.DataFrame(
        [
            {"agent": agent, "seed": seed, "episode": e, "metric": m}
            for agent, runs in curves.items()
            for seed, run in enumerate(runs)
            for e, m in enumerate(run)
        ]
    )
    protocol = spec.load("fig3b-sparse-mountaincar")
    table = reproduction.scores_table(made_up_reference(frame, set()), protocol, "ge,ge-paper")
    header, _, *lines = table.splitlines()
    assert header.endswith(
        "| P(ge > agent) [95% CI], seeds | P(ge-paper > agent) [95% CI], seeds |"
    )
    rows = {line.split(" | ")[0]: line.split(" | ")[1:] for line in lines}
    assert list(rows) == ["| `ge`", "| `ge-paper`", "| `dqn`"]  # the protocol's order
    assert rows["| `dqn`"][0] == "3" and rows["| `dqn`"][1].startswith("0.67 [")
    # over all episodes: ge's first seed reached the goal in 20 of 30, its second in none
    assert rows["| `ge`"][1].startswith("0.50 [") and rows["| `ge`"][3].startswith("0.33 [")
    # seeds 0 and 1 only: ge's 1 and 0 against dqn's 0.5 twice; ge-paper's 0 and 0 never above
    assert rows["| `dqn`"][4].startswith("0.50 [") and rows["| `dqn`"][4].endswith(", 2 seeds")
    assert rows["| `dqn`"][5].startswith("0.00 [")
    assert rows["| `ge-paper`"][4].startswith("0.75 [") and rows["| `ge-paper`"][5] == "- |"
    assert rows["| `ge`"][4] == "-"
    with pytest.raises(ValueError, match="ours=mine: not an agent of fig3b-sparse-mountaincar"):
        reproduction.scores_table(made_up_reference(frame, set()), protocol, "ge,mine")


def quick_reference(name: str, tmp_path: Path) -> tuple[Path, Reference]:
    """A built-in protocol run at its quick scale, and the reference files written from it."""
    run = ["--scale", "quick", *ONE_PROCESS, "--no-progress"]
    assert main(["run", name, "--out", str(tmp_path), *run]) == 0
    assert main(["reference", str(tmp_path / name), "--out", str(tmp_path / "ref")]) == 0
    return tmp_path / name, load_reference(str(tmp_path / "ref" / name))


def test_visited_states_count_only_the_first_episodes():
    visits = pd.DataFrame(
        [[1, 1, 0, 0, 0], [1, 1, 1, 1, 1]], columns=["s1", "s2", "s3", "s4", "s5"]
    ).assign(agent="ge-paper", seed=0, episode=[0, 1])
    frame = pd.DataFrame({"agent": ["ge-paper"], "seed": [0], "episode": [0], "metric": [0.0]})
    reference = made_up_reference(frame, set(), visits)
    assert reproduction.visited_states(reference, 1) == {"ge-paper": {0: 2}}
    assert reproduction.visited_states(reference, 2) == {"ge-paper": {0: 5}}


def test_state_visits_travel_in_reference_files_and_count_each_runs_states(tmp_path):
    folder, reference = quick_reference("fig2d-visits-n128", tmp_path)
    visits = load_sidecars(folder, "visits")
    order = ["agent", "seed", "episode"]
    got = reference.visits.sort_values(order).reset_index(drop=True)
    assert got.equals(visits.sort_values(order).reset_index(drop=True))
    protocol = spec.load("fig2d-visits-n128", scale="quick")
    counts = reproduction.visited_states(reference, protocol.budget.episodes_per_iteration)
    for agent, rows in visits.groupby("agent"):
        states = {
            seed: r.filter(regex=r"^s\d+$").to_numpy().any(axis=0).sum()
            for seed, r in rows.groupby("seed")
        }
        assert counts[agent] == states
    figures = folder_figures(folder, protocol, reference)  # the reference's visits beside ours
    labels = {line.get_label() for line in figures["visits"].axes[0].lines}
    for fig in figures.values():  # later tests draw on the current figure
        plt.close(fig)
    assert labels == {"ge-paper", "dqn", "ge-paper-ref", "dqn-ref"}
    table = reproduction.visits_table(reference, protocol, "ge-paper")
    assert table.splitlines()[2].startswith("| `ge-paper` | 2 |")
    assert reference.summaries[("dqn", 0)]["lockstep_batch"] == ["dqn/seed-0", "dqn/seed-1"]


def test_trajectories_travel_in_reference_files_as_the_grid_cells_each_iteration_visited(tmp_path):
    folder, reference = quick_reference("fig3d-mountaincar-visits", tmp_path)
    grid = reference.coverage_grid
    assert grid == {"low": [-1.2, -0.07], "high": [0.6, 0.07], "cells": 30}
    paths = load_sidecars(folder, "trajectories")
    protocol = spec.load("fig3d-mountaincar-visits", scale="quick")
    counts = reproduction.covered_cells(reference, protocol)
    assert sorted(counts) == [0, 1] and sorted(counts[1]) == ["dqn", "ge"]
    for (agent, seed, iteration), rows in paths.groupby(["agent", "seed", "iteration"]):
        # the cells of the run's observations, counted here by hand on the 30 x 30 grid
        cell = [
            np.floor((rows[f"obs_{d}"] - grid["low"][d]) / (grid["high"][d] - grid["low"][d]) * 30)
            .clip(0, 29)
            .astype(int)
            for d in (0, 1)
        ]
        assert counts[iteration][agent][seed] == len(set(zip(*cell, strict=True))) > 1
    header, _, ge_row, dqn_row = reproduction.coverage_table(
        reference, protocol, "ge"
    ).splitlines()
    assert "cells visited in iteration 1 (of 900), mean [95% CI]" in header
    assert ge_row.startswith("| `ge` | 2 | ") and ge_row.endswith(" | - |")
    assert dqn_row.split(" | ")[-1].endswith(", 2 seeds |")
    fig = reproduction._figure(reference, protocol)
    try:
        titles = [ax.get_title() for ax in fig.axes if ax.images]
        assert titles == [
            "ge, iteration 0",
            "ge, iteration 1",
            "dqn, iteration 0",
            "dqn, iteration 1",
        ]
        # each cell's shade: the share of ge's 2 runs whose iteration 0 visited it
        cells = reference.coverage.query("agent == 'ge' and iteration == 0")["cell"]
        shares = np.asarray(fig.axes[0].images[0].get_array()).T.ravel()
        expected = np.bincount(cells, minlength=900) / 2
        np.testing.assert_array_equal(shares, expected)
    finally:
        plt.close(fig)
    figures = folder_figures(folder, protocol, reference)  # the reference's cells beside ours
    titles = [ax.get_title() for ax in figures["coverage"].axes if ax.images]
    for fig in figures.values():
        plt.close(fig)
    assert [t.split(",")[0] for t in titles[::2]] == ["ge", "dqn", "dqn-ref", "ge-ref"]


def test_an_unbounded_observation_space_has_no_coverage_grid():
    from types import SimpleNamespace

    from eval_protocols.reference import observation_grid

    cartpole = SimpleNamespace(env_id="SparseCartPole-v0", env_kwargs={})
    assert observation_grid(cartpole) is None  # its velocities are unbounded
    mountaincar = SimpleNamespace(env_id="SparseMountainCar-v0", env_kwargs={})
    assert observation_grid(mountaincar)["cells"] == 30


def test_the_visits_figure_leaves_out_the_lucky_starts_as_its_table_does():
    name = "fig2d-visits-n128"
    fig = reproduction._figure(load_reference(name), spec.load(name))
    try:
        text = " ".join(t.get_text() for t in fig.findobj(match=lambda o: hasattr(o, "get_text")))
        assert "over 13 seeds" in text and "The 14 lucky starts are left out." in text, text
    finally:
        plt.close(fig)


def test_a_grid_table_has_a_row_per_rho_and_a_column_per_sigma_with_each_points_mean(tmp_path):
    folder, reference = quick_reference("fig5-ge-hparams-sparse-cartpole", tmp_path)
    protocol = spec.load("fig5-ge-hparams-sparse-cartpole", scale="quick")
    lines = reproduction.grid_table(reference, protocol, "ge").splitlines()
    assert lines[0] == "| rho \\ sigma | sigma = 1e-05 | sigma = 0.1 |"
    assert [line.split(" | ")[0] for line in lines[2:4]] == ["| -7", "| -1"]
    assert lines[-1] == "2 seeds per grid point."
    finals = load_results(folder).query("phase == 'train'")
    point = finals[finals["agent"] == "ge__rho=-1.0,sigma=0.1"]
    mean = point.groupby("seed")["metric"].apply(lambda m: m.to_numpy()[-3:].mean()).mean()
    assert lines[3].split(" | ")[2].startswith(f"{mean:.1f} [")


def test_a_grid_table_of_three_axes_has_a_row_per_pair_of_the_first_two(write_protocol):
    grid = {"learning_rate": [1e-3, 1e-4], "rho": [-7.0, -4.0], "resample": [10, 20]}
    protocol = spec.load(str(write_protocol(tiny_protocol(seeds=2, grid={"ge": grid}))))
    runs = [run for run in protocol.runs() if run.agent == "ge"]
    frame = pd.DataFrame(  # each point's runs end at its index in grid order, seed 1 one higher
        [
            {"agent": run.label, "seed": seed, "episode": e, "metric": float(i + seed)}
            for i, run in enumerate(runs)
            for seed in (0, 1)
            for e in range(protocol.metrics.window)
        ]
    )
    lines = reproduction.grid_table(made_up_reference(frame, set()), protocol, "ge").splitlines()
    assert lines[0] == "| learning_rate, rho \\ resample | resample = 10 | resample = 20 |"
    assert [line.split(" [")[0] for line in lines[2:6]] == [
        "| 0.001, -7 | 0.50",
        "| 0.001, -4 | 2.50",
        "| 0.0001, -7 | 4.50",
        "| 0.0001, -4 | 6.50",
    ]
    assert lines[2].split(" | ")[2].startswith("1.50 [")


def test_a_grid_of_a_goal_rate_shows_two_decimals_where_one_would_tie_its_points(write_protocol):
    protocol = spec.load(
        str(write_protocol(tiny_protocol(seeds=1, grid={"ge": {"rho": [-7.0, -4.0]}})))
    )
    runs = [run for run in protocol.runs() if run.agent == "ge"]
    frame = pd.DataFrame(  # goal rates 0.69 and 0.67: "0.7" both at one decimal
        [
            {"agent": run.label, "seed": 0, "episode": e, "metric": rate}
            for run, rate in zip(runs, (0.69, 0.67), strict=True)
            for e in range(protocol.metrics.window)
        ]
    )
    lines = reproduction.grid_table(made_up_reference(frame, set()), protocol, "ge").splitlines()
    assert [line.split(" [")[0] for line in lines[2:4]] == ["| -7 | 0.69", "| -4 | 0.67"]


def test_a_protocol_changed_without_new_reference_files_is_refused(written, monkeypatch):
    load = spec.load

    def with_more_seeds(name, scale=None):
        return dataclasses.replace(load(name, scale), seeds=tuple(range(30)))

    monkeypatch.setattr(reproduction.spec, "load", with_more_seeds)
    with pytest.raises(ValueError, match="fig2a-chain-n10 ran another experiment"):
        reproduction.check(written)


def test_a_block_of_a_protocol_whose_reference_lacks_an_agent_names_it_and_the_command():
    # a sweep in parts ships each agent's files as it finishes: a report waits for the last one
    shipped = load_reference("fig2a-chain-n10")
    part = dataclasses.replace(shipped, frame=shipped.frame[shipped.frame["agent"] != "bdqn"])
    block = reproduction.blocks(REPORT)[1]  # the cost line, which any agent's files would give
    with pytest.raises(ValueError) as refused:
        reproduction.render(block, ROOT, False, lambda name: (part, spec.load(name)))
    assert str(refused.value) == (
        "line 8: the shipped reference files of fig2a-chain-n10 lack agent bdqn: run them "
        "(ge-eval run fig2a-chain-n10 --agents bdqn) and write their reference files before "
        "reporting it"
    )
