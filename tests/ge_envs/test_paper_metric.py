import pytest

from ge_envs import paper_metric


@pytest.mark.parametrize(
    "env_id, expected",
    [
        ("ChainMDP-v0", 10.5),
        ("SparseCartPole-v0", 120.0),
        ("SparseMountainCar-v0", 1.0),
        ("SparseAcrobot-v0", -120.0),
        ("ge_envs:SparseAcrobot-v0", -120.0),
        ("SparseInvertedPendulum-v0", 120.0),
        ("SparseInvertedDoublePendulum-v0", 120.0),
        ("InvertedPendulum-v5", 10.5),
    ],
)
def test_paper_metric_of_each_task(env_id, expected):
    assert paper_metric(env_id, episode_return=10.5, length=120, terminated=True) == expected


def test_mountaincar_metric_is_zero_without_the_goal():
    assert paper_metric("SparseMountainCar-v0", 0.0, 200, terminated=False) == 0.0
