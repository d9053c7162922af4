import numpy as np
import pytest
from rliable import library as rly
from rliable import metrics as rly_metrics

from eval_protocols.metrics import (
    aggregate_scores,
    episodes_to_solve,
    final_scores,
    mean_with_ci,
    per_iteration_mean,
    performance_profiles,
    probability_of_improvement,
    state_visit_frequency,
    visit_trajectories,
    windowed_return,
)
from eval_protocols.metrics import score_matrices as metrics_score_matrices
from eval_protocols.report import score_matrices


def test_windowed_return_is_the_mean_of_the_last_window_episodes():
    np.testing.assert_array_equal(windowed_return([1, 2, 3, 4, 5], 2), [1, 1.5, 2.5, 3.5, 4.5])
    np.testing.assert_array_equal(windowed_return([0, 0, 9], 3), [0, 0, 3])
    np.testing.assert_array_equal(windowed_return([4, 8], 1), [4, 8])


def test_per_iteration_mean_averages_whole_iterations():
    np.testing.assert_array_equal(per_iteration_mean([1, 3, 5, 7, 9], 2), [2, 6])


def test_episodes_to_solve_is_the_first_episode_whose_window_reaches_the_threshold():
    assert episodes_to_solve([0, 0, 11, 11, 11], threshold=10, window=2) == 3
    assert episodes_to_solve([11, 0, 0], threshold=10, window=1) == 0
    assert np.isnan(episodes_to_solve([0, 5, 9], threshold=10, window=2))
    assert np.isnan(episodes_to_solve([11, 0, 0, 0], threshold=10, window=2))  # only full windows


def test_state_visit_frequency_is_the_windowed_visit_indicator():
    visits = np.array([[1, 1, 0], [1, 0, 0], [1, 1, 1], [1, 1, 1]])
    expected = np.array([[1, 1, 0], [1, 0.5, 0], [1, 0.5, 0.5], [1, 1, 1]])
    np.testing.assert_array_equal(state_visit_frequency(visits, 2), expected)


def test_visit_trajectories_select_the_chosen_iterations():
    chosen = visit_trajectories([0, 0, 1, 2], np.arange(8.0).reshape(4, 2), (0, 2))
    np.testing.assert_array_equal(chosen[0], [[0, 1], [2, 3]])
    np.testing.assert_array_equal(chosen[2], [[6, 7]])


def test_mean_with_ci_brackets_the_mean():
    values = np.random.default_rng(0).normal(size=(10, 4))
    mean, low, high = mean_with_ci(values)
    np.testing.assert_allclose(mean, values.mean(axis=0))
    assert np.all(low <= mean) and np.all(mean <= high) and np.all(low < high)
    constant = mean_with_ci(np.full((5, 2), 3.0))
    np.testing.assert_array_equal(constant, np.full((3, 2), 3.0))


def test_final_scores_average_the_last_window_episodes():
    np.testing.assert_array_equal(final_scores([[0, 1, 2, 3], [4, 4, 8, 8]], 2), [2.5, 8])


def test_aggregates_agree_with_rliable_on_the_exported_matrix():
    rng = np.random.default_rng(1)
    matrices = {"ge": rng.uniform(size=(5, 3)), "dqn": rng.uniform(size=(5, 3)) * 0.5}
    ours = aggregate_scores(matrices, reps=500, seed=3)
    np.random.seed(3)  # rliable resamples with numpy's global RNG
    points, intervals = rly.get_interval_estimates(
        matrices,
        lambda x: np.array(
            [
                rly_metrics.aggregate_iqm(x),
                rly_metrics.aggregate_mean(x),
                rly_metrics.aggregate_median(x),
                rly_metrics.aggregate_optimality_gap(x, 1.0),
            ]
        ),
        reps=500,
        random_state=np.random.RandomState(3),
    )
    for agent in matrices:
        assert ours[agent]["iqm"][0] == pytest.approx(points[agent][0])
        assert ours[agent]["median"][0] == pytest.approx(points[agent][2])
        assert ours[agent]["optimality_gap"][0] == pytest.approx(points[agent][3])
        assert ours[agent]["mean"][0] == pytest.approx(matrices[agent].mean())
        low, high = ours[agent]["iqm"][1:]
        assert low <= ours[agent]["iqm"][0] <= high
        assert ours[agent]["iqm"][1:] == pytest.approx(tuple(intervals[agent][:, 0]))
    state = np.random.get_state()
    assert aggregate_scores(matrices, reps=200, seed=5) == aggregate_scores(
        matrices, reps=200, seed=5
    )
    assert np.array_equal(np.random.get_state()[1], state[1])  # restored
    point, low, high = probability_of_improvement(matrices["ge"], matrices["dqn"], reps=500)
    direct = rly_metrics.probability_of_improvement(matrices["ge"], matrices["dqn"])
    assert point == pytest.approx(direct) and low <= point <= high


@pytest.mark.parametrize("runs_y", [5, 3])
def test_probability_of_improvement_is_rliables_for_the_same_seed(runs_y):
    rng = np.random.default_rng(2)
    x, y = rng.uniform(size=(5, 2)), rng.uniform(size=(runs_y, 2)) * 0.8
    x[0, 0] = y[0, 0]  # a tie counts a half
    ours = probability_of_improvement(x, y, reps=300, seed=4)
    np.random.seed(4)  # rliable resamples with numpy's global RNG
    points, intervals = rly.get_interval_estimates(
        {"pair": (x, y)}, rly_metrics.probability_of_improvement, reps=300
    )
    expected = (float(np.ravel(points["pair"])[0]), *np.ravel(intervals["pair"]))
    assert ours == pytest.approx(expected, abs=1e-12)


def test_score_matrices_export_runs_by_tasks():
    import pandas as pd

    def task(values):
        rows = []
        for seed, run in enumerate(values):
            for episode, v in enumerate(run):
                rows.append(
                    {
                        "agent": "ge",
                        "seed": seed,
                        "episode": episode,
                        "metric": v,
                        "phase": "train",
                    }
                )
        return pd.DataFrame(rows)

    frames = [task([[0, 2], [4, 6]]), task([[1, 1], [3, 5]])]
    for build in (score_matrices, metrics_score_matrices):  # report's, and the folder-aware one
        matrices = build(frames, window=1)
        np.testing.assert_array_equal(matrices["ge"], [[2, 1], [6, 5]])


def test_the_reports_probability_of_improvement_counts_every_pair_when_runs_differ_in_number():
    import types

    import pandas as pd

    from eval_protocols.report import _improvement_lines

    finals = {"ge": [0.5, 1.5], "ge-categorical": [1.0, 2.0, 3.0]}  # a ge run failed
    rows = [
        {"agent": agent, "seed": seed, "episode": 0, "metric": value, "phase": "train"}
        for agent, values in finals.items()
        for seed, value in enumerate(values)
    ]
    protocol = types.SimpleNamespace(metrics=types.SimpleNamespace(window=1))
    (line,) = _improvement_lines(pd.DataFrame(rows), protocol)[1:]
    # 5 of the 6 (ge-categorical, ge) pairs of runs improve: 1 > 0.5, 2 > both, 3 > both
    assert line.startswith("P(ge-categorical > ge) on the final windowed metric: 0.833 [")
    assert line.endswith("(95% CI, 3 and 2 runs)")


def test_performance_profiles_are_rliables_for_the_same_seed():
    rng = np.random.default_rng(5)
    matrices = {"ge": rng.uniform(size=(4, 2)), "dqn": rng.uniform(size=(6, 2)) * 0.7}
    taus = np.linspace(0.0, 1.0, 11)
    ours, our_cis = performance_profiles(matrices, taus, reps=200, seed=6)
    np.random.seed(6)
    theirs, their_cis = rly.create_performance_profile(matrices, taus, reps=200)
    for agent in matrices:
        np.testing.assert_allclose(ours[agent], theirs[agent])
        np.testing.assert_allclose(our_cis[agent], their_cis[agent])


def test_the_solve_threshold_is_the_protocols_or_the_tasks_at_its_episode_limit():
    from eval_protocols import spec
    from eval_protocols.metrics import solve_threshold

    def protocol(env, algorithm="dqn", **metrics):
        raw = {
            "name": "p",
            "env": env,
            "agents": {"a": {"algorithm": algorithm}},
            "seeds": 1,
            "budget": {"iterations": 1},
            "metrics": metrics,
        }
        return spec.parse(raw, "p.yaml")

    cartpole = {"id": "SparseCartPole-v0"}
    assert solve_threshold(protocol(cartpole)) == 475.0
    short = {"id": "SparseCartPole-v0", "kwargs": {"max_episode_steps": 200}}
    assert solve_threshold(protocol(short)) == pytest.approx(190.0)
    assert solve_threshold(protocol(short, solve_threshold=150)) == 150.0
    assert solve_threshold(protocol({"id": "SparseAcrobot-v0"})) == -100.0
    assert solve_threshold(protocol({"id": "InvertedPendulum-v5"}, "ddpg")) is None
    with pytest.raises(spec.ProtocolError, match="metrics.solve_threshold: must be a number"):
        protocol(cartpole, solve_threshold="high")
