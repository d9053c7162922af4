"""ge-eval aggregate: scores over several tasks from the command line."""

import re

from eval_protocols.cli import main
from tests.eval_protocols.protocol_helpers import ONE_PROCESS, agent_entry, chain, tiny_protocol

SMALL = {"hidden_sizes": [8], "learning_starts": 10}


def test_aggregate_over_three_tasks_prints_iqm_with_cis_and_writes_a_figure(tmp_path, capsys):
    for n in (4, 5, 6):
        path = tmp_path / f"chain-{n}.yaml"
        path.write_text(
            tiny_protocol(
                name=f"chain-{n}",
                env=chain(n),
                agents={"ge": agent_entry("ge", **SMALL), "dqn": agent_entry("dqn", **SMALL)},
                seeds=2,
                budget={"iterations": 1, "episodes_per_iteration": 2},
                metrics={"window": 2},
                scales=None,
            )
        )
        out = ["--out", str(tmp_path / "out"), *ONE_PROCESS, "--no-progress"]
        assert main(["run", str(path), *out]) == 0
    capsys.readouterr()
    figure = tmp_path / "agg"
    folders = [str(tmp_path / "out" / "chain-4"), str(tmp_path / "out" / "chain-5")]
    folders.append(str(tmp_path / "out" / "chain-6"))
    assert main(["aggregate", *folders, "--figure", str(figure)]) == 0
    text = capsys.readouterr().out
    assert "Aggregate over 3 tasks: `chain-4`, `chain-5`, `chain-6`" in text
    interval = r"\d\.\d{3} \[\d\.\d{3}, \d\.\d{3}\]"
    for agent in ("ge", "dqn"):
        assert re.search(rf"\| {agent} \| 2 \| {interval} \|", text), text
    assert re.search(rf"P\(ge > dqn\): {interval}", text)
    assert figure.with_suffix(".png").stat().st_size > 1000
    # an --out folder is its tasks
    assert main(["aggregate", str(tmp_path / "out"), "--figure", str(figure)]) == 0
    assert "Aggregate over 3 tasks" in capsys.readouterr().out
