"""The figures `ge-eval plot` writes: one legend clear of the axes, a caption with the seed count,
distinct colours per agent (the same in every figure), labelled panels and the CSVs' iterations.
"""

import itertools
from types import SimpleNamespace

import matplotlib.collections
import matplotlib.colors
import matplotlib.pyplot as plt
import numpy as np
import pandas as pd
import pytest

from eval_protocols import plots, spec
from eval_protocols.results import load_results
from eval_protocols.runner import run_protocol
from tests.eval_protocols.protocol_helpers import agent_entry, tiny_protocol

SMALL = {"hidden_sizes": [16], "learning_starts": 10}
FOUR_AGENTS = tiny_protocol(
    name="tiny-figures",
    description="four agents on a tiny chain",
    agents={a: agent_entry(a, **SMALL) for a in ("ge", "noisynet", "dqn", "bdqn")},
    seeds=3,
    budget={"iterations": 3, "episodes_per_iteration": 2, "eval_episodes": 2},
    metrics={"window": 2, "state_visits": True},
    scales=None,
)
GRID = tiny_protocol(
    name="tiny-grid",
    description="a grid agent beside a plain one",
    agents={a: agent_entry(a, **SMALL) for a in ("ge", "dqn")},
    seeds=2,
    budget={"iterations": 2, "episodes_per_iteration": 2, "eval_episodes": 1},
    metrics={"window": 2},
    scales=None,
    grid={"ge": {"rho": [-7.0, -1.0], "sigma": [1.0e-5, 1.0e-1]}},
)
AGENTS = ["bdqn", "dqn", "ge", "noisynet"]


def _run(tmp_path_factory, text: str):
    out = tmp_path_factory.mktemp("figures")
    path = out / "protocol.yaml"
    path.write_text(text)
    protocol = spec.load(str(path))
    run_protocol(protocol, out, progress=False)
    return out / protocol.name


@pytest.fixture(scope="module")
def four(tmp_path_factory):
    return _run(tmp_path_factory, FOUR_AGENTS)


@pytest.fixture(scope="module")
def grid(tmp_path_factory):
    return _run(tmp_path_factory, GRID)


def _figures(folder):
    figures = plots.folder_figures(folder, spec.load(str(folder / "protocol.yaml")))
    for fig in figures.values():
        fig.canvas.draw()  # lay the figure out, as saving does
    return figures


@pytest.fixture(scope="module")
def figures(four):
    figures = _figures(four)
    yield figures
    plt.close("all")


def _line_colours(fig) -> dict[str, tuple]:
    """Each labelled line's (or scatter's) RGB, checked the same wherever the label recurs."""
    colours = {}
    for ax in fig.axes:
        artists = [*ax.get_lines(), *ax.collections]
        for artist in artists:
            label = artist.get_label()
            if label.startswith("_") or not label:
                continue
            if isinstance(artist, matplotlib.collections.Collection):
                rgb = tuple(artist.get_facecolor()[0][:3])
            else:
                rgb = matplotlib.colors.to_rgb(artist.get_color())
            assert colours.setdefault(label, rgb) == pytest.approx(rgb), label
    return colours


def _bar_colours(fig) -> dict[str, tuple]:
    """The interval-estimate bars' RGB, by row (agent)."""
    return {
        bars.get_label(): matplotlib.colors.to_rgb(bars.patches[0].get_facecolor())
        for bars in fig.axes[0].containers
    }


def test_the_folder_gives_the_figures_plot_folder_writes(figures):
    assert list(figures) == [
        "curves",
        "visits",
        "interval-estimates",
        "performance-profile",
    ]


def test_every_figure_has_one_legend_outside_its_axes(figures):
    for name, fig in figures.items():
        assert all(ax.get_legend() is None for ax in fig.axes), name
        if name == "interval-estimates":  # rliable's rows are named by the y tick labels
            assert fig.legends == []
            labels = [t.get_text() for t in fig.axes[0].get_yticklabels()]
            assert labels == AGENTS
            continue
        assert len(fig.legends) == 1, name
        legend = fig.legends[0]
        assert [t.get_text() for t in legend.get_texts()] == AGENTS
        box = legend.get_window_extent()
        for ax in fig.axes:
            assert not box.overlaps(ax.get_window_extent()), name


def test_every_figure_has_a_caption_saying_what_the_bands_are_over_how_many_seeds(figures):
    captions = {name: plots.figure_caption(fig) for name, fig in figures.items()}
    assert captions == {
        "curves": "Bands: 95% bootstrap CI over 3 seeds (lines: the mean over seeds).",
        "visits": "Bands: 95% bootstrap CI over 3 seeds (lines: the mean over seeds).",
        "interval-estimates": (
            "Bars: 95% stratified bootstrap CI over 3 seeds (ticks: the point estimates)."
        ),
        "performance-profile": (
            "Bands: 95% stratified bootstrap CI over 3 seeds (lines: the fraction)."
        ),
    }


def test_the_caption_gives_each_agents_seeds_where_they_differ(four):
    frame = load_results(four)
    frame = frame[(frame["agent"] != "dqn") | (frame["seed"] != 2)]
    fig = plots.curves_figure(frame, spec.load(str(four / "protocol.yaml")))
    assert plots.figure_caption(fig) == (
        "Bands: 95% bootstrap CI over 2-3 seeds per agent (bdqn 3, dqn 2, ge 3, noisynet 3) "
        "(lines: the mean over seeds)."
    )
    plt.close(fig)


def test_agents_have_clearly_distinct_colours_the_same_in_every_figure(figures):
    everywhere = {}
    for name, fig in figures.items():
        colours = _bar_colours(fig) if name == "interval-estimates" else _line_colours(fig)
        assert sorted(colours) == AGENTS, name
        for a, b in itertools.combinations(colours, 2):
            distance = plots.colour_distance(colours[a], colours[b])
            assert distance >= plots.MIN_COLOUR_DISTANCE, (name, a, b, distance)
        for agent, rgb in colours.items():
            assert everywhere.setdefault(agent, rgb) == pytest.approx(rgb), (name, agent)
    for agent, rgb in plots.palette(AGENTS).items():
        assert everywhere[agent] == pytest.approx(rgb)


def test_the_built_in_algorithms_have_clearly_distinct_fixed_colours():
    value_learners = ["ge", "noisynet", "dqn", "bdqn", "c51", "ge-categorical"]
    ddpg = ["ddpg", "ddpg-ge", "ddpg-noisynet"]
    for group in (value_learners, ddpg):  # a protocol holds agents of one group
        colours = plots.palette(group)
        for a, b in itertools.combinations(group, 2):
            assert plots.colour_distance(colours[a], colours[b]) >= 40, (a, b)
    alone, together = plots.palette(["bdqn"]), plots.palette([*value_learners, "other"])
    assert alone["bdqn"] == together["bdqn"]


def test_an_outside_label_takes_a_colour_clear_of_the_others():
    labels = ["ge", "noisynet", "dqn", "bdqn", "c51", "ge-categorical", "mine", "yours"]
    colours = plots.palette(labels)
    for a, b in itertools.combinations(labels, 2):
        assert plots.colour_distance(colours[a], colours[b]) >= 25, (a, b)
    assert plots.palette(labels) == colours  # the same labels, the same colours


def test_grid_points_are_distinct_shades_of_their_agents_colour():
    colours = plots.palette([f"ge__rho={r}" for r in (-10, -7, -4, -1)])
    shades = list(colours.values())
    for a, b in itertools.combinations(shades, 2):
        assert plots.colour_distance(a, b) >= 15
    hue = matplotlib.colors.rgb_to_hsv(matplotlib.colors.to_rgb(plots.ALGORITHM_COLOURS["ge"]))[0]
    assert all(matplotlib.colors.rgb_to_hsv(s)[0] == pytest.approx(hue, abs=0.01) for s in shades)


def test_the_greedy_panel_says_what_it_plots(figures):
    train, greedy = figures["curves"].axes
    assert (train.get_title(), greedy.get_title()) == ("training episodes", "greedy evaluation")
    assert train.get_ylabel() == "return (window 2)"
    assert greedy.get_ylabel() == "greedy eval return\n(mean over eval episodes, 2 per iteration)"


def test_curves_plot_the_csvs_iterations_on_integer_ticks(four, figures):
    frame = load_results(four)
    train, greedy = figures["curves"].axes
    assert sorted(frame["iteration"].unique()) == [0, 1, 2]
    for ax, phase in ((train, "train"), (greedy, "eval")):
        assert ax.get_xlabel() == "iteration (2 episodes)"
        ticks = [t for t in ax.get_xticks() if ax.get_xlim()[0] <= t <= ax.get_xlim()[1]]
        assert ticks == [0, 1, 2]
        for line in ax.get_lines():
            rows = frame[(frame["phase"] == phase) & (frame["agent"] == line.get_label())]
            assert list(line.get_xdata()) == sorted(rows["iteration"].unique())
    for line in greedy.get_lines():  # the mean over seeds of each iteration's eval episodes
        rows = frame[(frame["phase"] == "eval") & (frame["agent"] == line.get_label())]
        expected = rows.groupby(["iteration", "seed"])["metric"].mean().groupby("iteration")
        np.testing.assert_allclose(line.get_ydata(), expected.mean().to_numpy())


def test_the_sensitivity_figure_has_one_legend_for_both_panels(grid):
    protocol, frame = spec.load(str(grid / "protocol.yaml")), load_results(grid)
    fig = plots.sensitivity_figure(frame, protocol, "ge", ["rho", "sigma"])
    fig.canvas.draw()
    assert all(ax.get_legend() is None for ax in fig.axes) and len(fig.legends) == 1
    texts = [t.get_text() for t in fig.legends[0].get_texts()]
    assert texts == ["sigma = 1e-05", "sigma = 0.1", "rho = -7", "rho = -1"]
    for ax in fig.axes:
        assert not fig.legends[0].get_window_extent().overlaps(ax.get_window_extent())
    left, right = (_line_colours_by_axes(ax) for ax in fig.axes)
    for a, b in itertools.product(left.values(), right.values()):  # one colour, one meaning
        assert plots.colour_distance(a, b) >= 10
    assert plots.figure_caption(fig) == (
        "Bands: 95% bootstrap CI over 2 seeds per grid point (points: the mean over seeds)."
    )
    plt.close(fig)


def test_the_curves_of_a_grid_give_each_point_its_own_shade(grid):
    protocol, frame = spec.load(str(grid / "protocol.yaml")), load_results(grid)
    fig = plots.curves_figure(frame, protocol)
    curves = _line_colours(fig)
    assert sorted(curves) == ["dqn", *sorted(f"ge__{p}" for p in _grid_points())]
    for a, b in itertools.combinations(curves, 2):
        assert plots.colour_distance(curves[a], curves[b]) >= 15, (a, b)
    assert len(fig.legends) == 1 and len(fig.legends[0].get_texts()) == 5
    plt.close(fig)


def _grid_points():
    return [f"rho={rho},sigma={sigma:g}" for rho in (-1.0, -7.0) for sigma in (0.1, 1e-5)]


def _line_colours_by_axes(ax):
    return {
        line.get_label(): matplotlib.colors.to_rgb(line.get_color()) for line in ax.get_lines()
    }


def test_the_trajectory_figure_titles_each_panel_with_the_csvs_iteration():
    points = pd.DataFrame(
        {
            "agent": ["ge", "dqn", "ge", "dqn"],
            "seed": [0, 0, 1, 1],
            "iteration": [0, 0, 2, 2],
            "obs_0": [-0.5, 0.1, -0.4, 0.0],
            "obs_1": [0.0, 0.01, 0.02, 0.0],
        }
    )
    protocol = SimpleNamespace(
        name="t", description="trajectories", metrics=SimpleNamespace(trajectory_iterations=(0, 2))
    )
    fig = plots.trajectories_figure(points, protocol)
    fig.canvas.draw()
    assert [ax.get_title() for ax in fig.axes] == ["iteration 0", "iteration 2"]
    assert all(ax.get_legend() is None for ax in fig.axes) and len(fig.legends) == 1
    assert [t.get_text() for t in fig.legends[0].get_texts()] == ["dqn", "ge"]
    assert plots.figure_caption(fig) == (
        "Points: every step of the iteration's training episodes, 2 seeds pooled (no bands)."
    )
    plt.close(fig)
