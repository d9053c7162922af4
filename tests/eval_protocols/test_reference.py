"""Reference results: compact files per agent, and a user's study reported beside them."""

import json

import pandas as pd
import pytest
import yaml

from eval_protocols import spec
from eval_protocols.cli import main
from eval_protocols.reference import experiment, load_reference, shipped_labels, shipped_names
from eval_protocols.reproduction import agents_to_run
from eval_protocols.results import load_results
from tests.eval_protocols.protocol_helpers import ONE_PROCESS

RUN = ("--scale", "quick", *ONE_PROCESS, "--no-progress")


@pytest.fixture(scope="module")
def built_in(tmp_path_factory):
    """fig2b-chain-n50 at its quick scale, and its reference files written from the results."""
    out = tmp_path_factory.mktemp("reference")
    assert main(["run", "fig2b-chain-n50", "--out", str(out), *RUN]) == 0
    folder = out / "fig2b-chain-n50"
    assert main(["reference", str(folder), "--out", str(out / "shipped")]) == 0
    return folder, out / "shipped" / "fig2b-chain-n50"


def study(tmp_path, **changes):
    """A user's study of the same task as fig2b-chain-n50 quick: its own DQN, as ``mine``."""
    raw = yaml.safe_load(spec.protocol_path("fig2b-chain-n50").read_text())
    raw.update(name="my-study", agents={"mine": {"algorithm": "dqn", "config": {"epsilon": 0.3}}})
    raw["scales"]["quick"].update(changes)
    path = tmp_path / "my-study.yaml"
    path.write_text(yaml.safe_dump(raw, sort_keys=False))
    assert main(["run", str(path), "--out", str(tmp_path), *RUN]) == 0
    return tmp_path / "my-study"


def test_a_reference_holds_what_the_report_reads_of_each_run(built_in):
    folder, reference_folder = built_in
    reference = load_reference(str(reference_folder))
    assert reference.labels == ["bdqn", "dqn", "ge", "ge-paper", "noisynet", "noisynet-ge"]
    frame = load_results(folder)
    for column in ("agent", "seed", "episode", "iteration", "phase", "metric", "env_steps"):
        theirs = reference.frame.sort_values(["agent", "seed", "phase", "episode"])[column]
        ours = frame.sort_values(["agent", "seed", "phase", "episode"])[column]
        assert list(theirs) == list(ours), column
    assert reference.summaries[("ge", 0)]["resolved_config"]["resample"] == 10
    # each run's widths (where its q has them) and dead units, from its training log's last row
    final = reference.final_log.set_index(["agent", "seed"])
    widths = final["sigma_theta_0"].notna().groupby(level="agent").all()
    assert sorted(widths[widths].index) == ["ge", "ge-paper", "noisynet", "noisynet-ge"]
    for agent, columns in (("ge", ["sigma_theta_0", "sigma_theta_max"]), ("dqn", [])):
        log = pd.read_csv(folder / "runs" / agent / "seed-1.training.csv").iloc[-1]
        for column in [*columns, "dead_units_0", "dead_units_1"]:
            assert final.loc[(agent, 1), column] == log[column]


def test_a_study_of_the_same_task_reports_beside_the_reference(built_in, tmp_path, capsys):
    _, reference_folder = built_in
    folder = study(tmp_path)
    capsys.readouterr()
    assert main(["report", str(folder), "--reference", str(reference_folder)]) == 0
    text = capsys.readouterr().out
    for label in ("mine", "ge", "ge-paper", "noisynet", "dqn", "bdqn"):
        assert f"| {label} | 2 of 2 finished" in text
    assert "the reference runs of" in text and "P(mine > ge-paper)" in text
    assert "P(mine > bdqn)" in text and "P(ge > " not in text  # ours over theirs only
    assert main(["plot", str(folder), "--reference", str(reference_folder)]) == 0
    assert (folder / "curves-vs-fig2b-chain-n50.png").stat().st_size > 1000


def test_another_budget_is_refused_with_one_line_naming_it(built_in, tmp_path, capsys):
    _, reference_folder = built_in
    folder = study(tmp_path, budget={"iterations": 3, "episodes_per_iteration": 5})
    capsys.readouterr()
    for command in ("report", "plot"):
        assert main([command, str(folder), "--reference", str(reference_folder)]) == 2
        err = capsys.readouterr().err.strip()
        assert len(err.splitlines()) == 1 and "its budget is" in err, err
        assert '"iterations": 2' in err and '"iterations": 3' in err


def test_a_folder_of_the_earlier_seed_schedule_is_refused_by_the_reference(
    built_in, tmp_path, capsys
):
    import shutil

    folder, reference_folder = built_in
    old = tmp_path / "old"
    shutil.copytree(folder, old)
    for path in old.glob("runs/*/seed-*.json"):  # as version 1 wrote them: no seed_schedule
        summary = json.loads(path.read_text())
        del summary["seed_schedule"]
        path.write_text(json.dumps(summary))
    for command in ("report", "plot"):
        assert main([command, str(old), "--reference", str(reference_folder)]) == 2
        err = capsys.readouterr().err.strip()
        assert len(err.splitlines()) == 1 and "its seed schedule is 2, this folder's 1" in err


def test_a_missing_reference_names_the_shipped_ones(built_in, capsys):
    folder, _ = built_in
    assert main(["report", str(folder), "--reference", "no-such-protocol"]) == 2
    assert "neither a shipped reference" in capsys.readouterr().err


def test_every_figure_of_the_paper_ships_reference_files():
    figures = [n for n in spec.builtin_names() if n.startswith("fig")]
    assert set(figures) <= set(shipped_names())
    # every agent's (and a tuned one's whole tuning sweep: the test of each shipped reference)
    for name in figures:
        assert not agents_to_run(spec.load(name), shipped_labels(name)), name


FIGURES = sorted(
    n for n in shipped_names() if n == "fig2b-chain-n50" or n.startswith(("fig3", "fig4"))
)
"""The shipped references of Figures 3 and 4 (a part of one reports too) and one of Figure 2's."""


@pytest.mark.parametrize("name", FIGURES)
def test_a_full_budget_study_reports_beside_each_shipped_figure(name, tmp_path, capsys):
    # a user's study of the figure's task and budget: here the shipped runs of one of its agents,
    # relabelled "mine" and written as a results folder, so that no test trains a full budget
    shipped = load_reference(name)
    theirs = shipped.labels[-1]
    algorithm = spec.load(name).agents[theirs].algorithm
    folder = tmp_path / "my-study"
    source = dict(spec.load(name).source, name="my-study")
    source.pop("tune", None)
    source["agents"] = {"mine": {"algorithm": algorithm}}
    folder.mkdir()
    (folder / "protocol.yaml").write_text(yaml.safe_dump(source, sort_keys=False))
    mine = shipped.frame[shipped.frame["agent"] == theirs].assign(agent="mine")
    for seed, rows in mine.groupby("seed"):
        path = folder / "runs" / "mine" / f"seed-{seed}"
        path.parent.mkdir(parents=True, exist_ok=True)
        rows.to_csv(path.with_suffix(".csv"), index=False)
        summary = {**shipped.summaries[(theirs, seed)], "seed": int(seed), "seed_schedule": 2}
        path.with_suffix(".json").write_text(json.dumps(summary))
    assert main(["report", str(folder), "--reference", name]) == 0
    text = capsys.readouterr().out
    runs = len(spec.load(name).seeds)
    for label in ("mine", *shipped.labels):
        assert f"| {label} | {runs} of {runs} finished" in text, label
    ours, reference = _row(text, "mine"), _row(text, theirs)  # the same runs: the same numbers
    assert ours[2] == reference[2] and ours[4:] == reference[4:]  # (IQM's resamples come in turn)
    assert ours[3].split()[0] == reference[3].split()[0]
    for label in shipped.labels:
        assert f"P(mine > {label}) on the final windowed metric: " in text


def _row(text: str, agent: str) -> list[str]:
    line = next(li for li in text.splitlines() if li.startswith(f"| {agent} |"))
    return [cell.strip() for cell in line.strip("|").split("|")]


def test_a_quick_study_is_refused_by_the_full_budget_reference(built_in, capsys):
    folder, _ = built_in
    assert main(["report", str(folder), "--reference", "fig2b-chain-n50"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "--reference fig2b-chain-n50: its budget is" in err


@pytest.mark.parametrize("name", shipped_names())
def test_every_shipped_reference_is_of_its_built_in_protocol(name):
    reference = load_reference(name)
    protocol = spec.load(name)
    assert reference.experiment == experiment(protocol)  # task, budget, window, seeds, schedule
    labels = {run.label for run in protocol.runs()}  # a grid's points are labels too
    assert reference.labels and set(reference.labels) <= labels  # a part ships its own agents
    runs = reference.frame[reference.frame["phase"] == "train"].groupby(["agent", "seed"])
    assert runs.ngroups == len(reference.labels) * len(protocol.seeds)
    assert (runs.size() == protocol.budget.episodes).all()
    if protocol.tune is not None:  # with the whole tuning sweep of each agent it holds
        sweep = protocol.tuning()
        assert reference.tuning.experiment == experiment(sweep)
        tuned = set(reference.labels) & set(protocol.tune.grid)
        assert set(reference.tuning.labels) == {r.label for r in sweep.runs() if r.agent in tuned}
        runs = reference.tuning.frame.query("phase == 'train'").groupby(["agent", "seed"])
        assert runs.ngroups == len(reference.tuning.labels) * len(sweep.seeds)
