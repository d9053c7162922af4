"""Several protocols on one pool: the expected cost of a job, the schedule, and the CLI."""

from pathlib import Path

import pytest

import eval_protocols.executors as executors
from eval_protocols import spec
from eval_protocols.cli import main
from eval_protocols.horizons import horizon
from eval_protocols.runner import Job, expected_cost, plan, run_protocols, schedule
from eval_protocols.spec import Run
from tests.eval_protocols.protocol_helpers import (
    ONE_PROCESS,
    agent_entry,
    chain,
    csv_bytes,
    tiny_fields,
    tiny_protocol,
)

SMALL = tiny_fields()["agents"]["dqn"]["config"]  # TINY's small network
OTHER = tiny_protocol(
    name="tiny-chain-b",
    description=None,
    env=chain(8),
    agents={"noisynet": agent_entry("noisynet", **SMALL), "bdqn": agent_entry("bdqn", **SMALL)},
    seeds=2,
    budget={"iterations": 2, "episodes_per_iteration": 2},
    metrics={"window": 2},
    scales={"quick": {"seeds": 1}},
)
NO_QUICK = tiny_protocol(
    name="tiny-no-quick",
    description=None,
    agents={"dqn": agent_entry("dqn", **SMALL)},
    seeds=1,
    budget={"iterations": 1, "episodes_per_iteration": 2},
    metrics=None,
    scales=None,
)


def make_job(env=None, iterations=2, algorithm="dqn", seeds=(0, 1, 2), name="p"):
    raw = {
        "name": name,
        "env": env or {"id": "ChainMDP-v0", "kwargs": {"n": 10}},
        "agents": {"a": {"algorithm": algorithm}},
        "seeds": 8,
        "budget": {"iterations": iterations},
    }
    protocol = spec.parse(raw, "test")
    run = protocol.runs()[0]
    return Job(protocol, tuple((run, seed) for seed in seeds), Path("unused"))


def test_a_longer_budget_costs_more():
    assert expected_cost(make_job(iterations=3)) > expected_cost(make_job(iterations=2))


def test_a_longer_horizon_costs_more():
    short = make_job(env={"id": "ChainMDP-v0", "kwargs": {"n": 10}})
    long = make_job(env={"id": "ChainMDP-v0", "kwargs": {"n": 50}})
    assert expected_cost(long) > expected_cost(short)


def test_more_seeds_cost_more():
    assert expected_cost(make_job(seeds=(0, 1, 2))) > expected_cost(make_job(seeds=(0, 1)))


def test_a_costlier_algorithm_costs_more_and_an_outside_agent_counts_like_dqn():
    costs = [expected_cost(make_job(algorithm=a)) for a in ("dqn", "noisynet", "ge", "bdqn")]
    assert costs == sorted(costs) and len(set(costs)) == 4
    dqn = make_job()
    mine = Run("mine", "mine", "", "my_package:Agent", {})
    outside = Job(dqn.protocol, tuple((mine, seed) for _, seed in dqn.members), dqn.out)
    assert expected_cost(outside) == expected_cost(dqn)


@pytest.mark.parametrize("n", [3, 10, 50, 128])
def test_the_chain_horizon_is_n_plus_9(n):
    assert horizon("ChainMDP-v0", {"n": n}) == n + 9
    assert horizon("ge_envs:ChainMDP-v0", {"n": n}) == n + 9


def test_the_horizon_is_the_default_chain_or_the_registered_limit_or_the_kwarg():
    assert horizon("ChainMDP-v0", {}) == 19
    assert horizon("SparseMountainCar-v0", {}) == 200
    assert horizon("SparseMountainCar-v0", {"max_episode_steps": 30}) == 30
    assert horizon("GaussianBandit-v0", {}) == 1


def test_schedule_puts_the_longest_first_and_orders_ties_the_same_whatever_the_input_order():
    jobs = [
        make_job(algorithm="dqn", seeds=(0,)),
        make_job(algorithm="ge", seeds=(0,)),
        make_job(algorithm="dqn", iterations=9, seeds=(0,)),
        make_job(algorithm="dqn", seeds=(1,)),  # ties the first
        make_job(algorithm="dqn", seeds=(0,), name="o"),  # ties the first
    ]
    ordered = schedule(jobs)
    assert ordered[0] is jobs[2] and ordered[1] is jobs[1]
    costs = [expected_cost(j) for j in ordered]
    assert costs == sorted(costs, reverse=True)
    assert [(j.protocol.name, j.keys) for j in ordered[2:]] == [
        ("o", ["a/seed-0"]),
        ("p", ["a/seed-0"]),
        ("p", ["a/seed-1"]),
    ]
    assert schedule(reversed(jobs)) == ordered


def test_figure_2_starts_with_the_100_state_chain_and_ends_with_the_visits_protocol(tmp_path):
    names = ("fig2a-chain-n10", "fig2b-chain-n50", "fig2c-chain-n100", "fig2d-visits-n128")
    jobs = schedule(j for name in names for j in plan(spec.load(name), tmp_path))
    first = [(j.protocol.name, j.members[0][0].label, len(j.members)) for j in jobs[:3]]
    assert first == [  # bdqn costs most: the longest chain's batches of its 20 seeds first
        ("fig2c-chain-n100", "bdqn", 8),
        ("fig2c-chain-n100", "bdqn", 8),
        ("fig2c-chain-n100", "bdqn", 4),
    ]
    assert {j.protocol.name for j in jobs[-2:]} == {"fig2d-visits-n128"}


def test_run_protocols_executes_the_jobs_of_all_protocols_longest_first(
    write_protocol, tmp_path, monkeypatch
):
    protocols = [spec.load(str(write_protocol(OTHER, "b.yaml"))), spec.load(str(write_protocol()))]
    order = []

    def fake_execute(job, episodes_done=None):
        order.append(job)
        return {key: "done" for key in job.keys}

    monkeypatch.setattr(executors, "execute", fake_execute)
    results = run_protocols(protocols, tmp_path, jobs=1, progress=False)
    every_job = [j for p in protocols for j in plan(p, tmp_path)]
    assert order == schedule(every_job) and len(order) == 4
    assert (order[0].protocol.name, order[0].members[0][0].label) == ("tiny-chain-b", "bdqn")
    assert list(results) == ["tiny-chain-b", "tiny-chain"]
    assert set(results["tiny-chain"]) == {f"{a}/seed-{s}" for a in ("ge", "dqn") for s in range(3)}


@pytest.mark.parametrize("jobs", ["1", pytest.param("2", marks=pytest.mark.pool)])
def test_several_protocols_in_one_run_write_the_same_bytes_as_one_by_one(
    write_protocol, tmp_path, capsys, jobs
):
    paths = [str(write_protocol()), str(write_protocol(OTHER, "b.yaml"))]
    options = ["--scale", "quick", "--no-progress"]
    for path in paths:
        assert main(["run", path, "--out", str(tmp_path / "alone"), *ONE_PROCESS, *options]) == 0
    capsys.readouterr()
    assert main(["run", *paths, "--out", str(tmp_path / "pool"), "--jobs", jobs, *options]) == 0
    lines = capsys.readouterr().out.splitlines()
    alone, pool = csv_bytes(tmp_path / "alone"), csv_bytes(tmp_path / "pool")
    assert len(alone) == 2 * 2 * 3 + 2 * 1 * 2  # results, visits, training logs; results, logs
    assert pool == alone
    for name in ("tiny-chain", "tiny-chain-b"):
        path = Path(name) / "protocol.yaml"
        assert (tmp_path / "pool" / path).read_bytes() == (tmp_path / "alone" / path).read_bytes()
    assert lines == [
        f"4 runs done, 0 failed, results in {tmp_path / 'pool' / 'tiny-chain'}",
        f"2 runs done, 0 failed, results in {tmp_path / 'pool' / 'tiny-chain-b'}",
    ]


def test_a_bad_second_protocol_name_is_one_line_naming_it_and_nothing_runs(
    write_protocol, tmp_path, capsys
):
    out = tmp_path / "out"
    status = main(["run", str(write_protocol()), "fig9z-nothing", "--out", str(out)])
    err = capsys.readouterr().err
    assert status == 2 and err.count("\n") == 1 and "fig9z-nothing" in err
    assert not out.exists()


def test_a_protocol_lacking_the_scale_is_one_line_naming_it_and_nothing_runs(
    write_protocol, tmp_path, capsys
):
    out, lacking = tmp_path / "out", write_protocol(NO_QUICK, "lacking.yaml")
    status = main(
        ["run", str(write_protocol()), str(lacking), "--scale", "quick", "--out", str(out)]
    )
    err = capsys.readouterr().err
    assert status == 2 and err.count("\n") == 1 and str(lacking) in err and "quick" in err
    assert not out.exists()


def test_the_same_protocol_twice_is_an_error_and_nothing_runs(write_protocol, tmp_path, capsys):
    path, out = str(write_protocol()), tmp_path / "out"
    assert main(["run", path, path, "--out", str(out), "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "tiny-chain" in err and "twice" in err
    assert not out.exists()
