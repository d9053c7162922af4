import dataclasses

import numpy as np
import pytest
import torch

from ge_agents import LearnerConfig, make_agent
from tests.ge_agents.helpers import chain_agent, run_steps


def test_defaults_are_the_first_authors_but_ges_prior_and_sigma():
    config = LearnerConfig()
    assert (config.learning_rate, config.batch_size, config.gamma) == (1e-3, 64, 0.99)
    assert (config.learning_starts, config.target_update_period) == (500, 100)
    assert config.hidden_sizes == (100, 100)
    # chosen by this package's measurements (docs/ge-widths.md); the first author used a flat
    # prior and sigma = 0.1
    assert (config.prior_scale, config.hidden_prior_scale, config.sigma) == (3.0, 0.3, 0.01)
    assert float(torch.nn.functional.softplus(torch.tensor(config.rho))) == pytest.approx(0.017)
    with pytest.raises(dataclasses.FrozenInstanceError):
        config.sigma = 1.0


def test_unknown_field_is_an_error_naming_it_and_the_allowed_fields():
    with pytest.raises(
        ValueError, match=r"unknown config field 'lr'; allowed fields: .*learning_rate"
    ):
        LearnerConfig.from_dict({"lr": 1e-3})


@pytest.mark.parametrize(
    "field, value, message",
    [
        ("batch_size", 6.5, "batch_size' must be of type int"),
        ("learning_rate", "fast", "learning_rate' must be of type float"),
        ("hidden_sizes", (64, "x"), "hidden_sizes' must be of type"),
        ("noise", "gaussian", r"noise' must be one of \('independent', 'factorized', 'ge'\)"),
        ("head_hidden_layer", "yes", "head_hidden_layer' must be of type bool"),
        ("resample", "never", "resample' must be None, one of"),
        ("resample", 0, "resample' must be None, one of"),
        ("gamma", 1.5, r"gamma' must be in \[0, 1\]"),
        ("sigma", 0.0, "sigma' must be > 0"),
        ("target_noise", 1, "target_noise' must be of type bool"),
    ],
)
def test_ill_typed_or_out_of_range_field_is_an_error_naming_it(field, value, message):
    with pytest.raises(ValueError, match=message):
        LearnerConfig.from_dict({field: value})


def test_make_agent_rejects_unknown_algorithm_and_continuous_actions():
    _, env = chain_agent("dqn")
    with pytest.raises(
        ValueError, match=r"algorithm must be one of \['bdqn', 'c51', 'ddpg', 'ddpg-ge'"
    ):
        make_agent("c52", env.observation_space, env.action_space)
    import gymnasium as gym

    with pytest.raises(ValueError, match="action_space must be gymnasium.spaces.Discrete"):
        make_agent("ge", env.observation_space, gym.spaces.Box(-1, 1, (1,)))


@pytest.mark.parametrize("algorithm", ["dqn", "noisynet", "ge", "bdqn"])
def test_save_load_round_trip_gives_identical_greedy_actions(algorithm, tmp_path, monkeypatch):
    agent, env = chain_agent(algorithm, learning_starts=50)
    run_steps(agent, env, 200)
    path = tmp_path / "agent.pt"
    agent.save(path)
    calls = []
    original = torch.load
    monkeypatch.setattr(torch, "load", lambda *a, **k: calls.append(k) or original(*a, **k))
    restored, _ = chain_agent(algorithm, learning_starts=50, seed=99)
    restored.load(path)
    assert calls == [{"weights_only": True}]
    observations = np.tril(np.ones((10, 10), dtype=np.float32))  # every thermometer state
    for obs in observations:
        assert restored.act(obs, explore=False) == agent.act(obs, explore=False)
        np.testing.assert_array_equal(restored.q_values(obs, False), agent.q_values(obs, False))


def test_load_refuses_a_state_of_another_algorithm(tmp_path):
    agent, _ = chain_agent("dqn")
    agent.save(tmp_path / "dqn.pt")
    other, _ = chain_agent("ge")
    with pytest.raises(ValueError, match="holds .*'algorithm': 'dqn'"):
        other.load(tmp_path / "dqn.pt")


def test_one_seed_of_a_lockstep_agent_saves_as_a_single_agent(tmp_path):
    import gymnasium as gym

    env = gym.make("ChainMDP-v0", n=10)
    batch = make_agent("ge", env.observation_space, env.action_space, seed=[4, 5, 6])
    batch.save(tmp_path / "seed-5.pt", seed_index=1)
    single = make_agent("ge", env.observation_space, env.action_space, seed=5)
    single.load(tmp_path / "seed-5.pt")
    obs = np.tril(np.ones((10, 10), dtype=np.float32))[3]
    np.testing.assert_array_equal(
        single.q_values(obs, False), batch.q_values(np.stack([obs] * 3), False)[1]
    )


def test_load_restores_the_random_streams(tmp_path):
    agent, env = chain_agent("ge", learning_starts=50)
    run_steps(agent, env, 120)
    agent.save(tmp_path / "ge.pt")
    restored, _ = chain_agent("ge", learning_starts=50, seed=42)
    restored.load(tmp_path / "ge.pt")
    obs = np.tril(np.ones((10, 10), dtype=np.float32))[2]
    for _ in range(3):  # the same theta ~ q draws as the saved agent would make next
        np.testing.assert_array_equal(restored.q_values(obs), agent.q_values(obs))


@pytest.mark.parametrize("algorithm", ["ge", "c51", "ddpg-ge"])
def test_load_agent_rebuilds_an_agent_from_its_file_alone(algorithm, tmp_path):
    from ge_agents import load_agent
    from tests.ge_agents.helpers import task_agent

    agent, env = task_agent(algorithm, seed=3, learning_starts=50, sigma=0.2)
    run_steps(agent, env, 120)
    agent.save(tmp_path / "agent.pt")
    restored = load_agent(tmp_path / "agent.pt")
    assert (restored.algorithm.name, restored.seeds, restored.batched) == (algorithm, [3], False)
    assert restored.config == agent.config and restored.config.sigma == 0.2
    assert restored.action_space == env.action_space
    obs = env.observation_space.sample()
    np.testing.assert_array_equal(restored.act(obs, explore=False), agent.act(obs, explore=False))
    np.testing.assert_array_equal(restored.act(obs), agent.act(obs))  # the same random streams


def test_load_agent_keeps_a_lockstep_batch_and_its_per_seed_configs(tmp_path):
    import gymnasium as gym

    from ge_agents import load_agent

    env = gym.make("ChainMDP-v0", n=10)
    configs = [{"sigma": 0.1}, {"sigma": 0.3}]
    batch = make_agent("ge", env.observation_space, env.action_space, configs, seed=[4, 5])
    batch.save(tmp_path / "batch.pt")
    restored = load_agent(tmp_path / "batch.pt")
    assert restored.batched and restored.seeds == [4, 5]
    assert [c.sigma for c in restored.seed_configs] == [0.1, 0.3]


def test_the_training_log_entry_has_the_mean_abs_q_without_touching_the_random_streams():
    (agent, env), (twin, twin_env) = (chain_agent("ge", learning_starts=50) for _ in range(2))
    assert np.isnan(agent.diagnostics()["mean_abs_q"])  # nothing stored yet
    first = run_steps(agent, env, 60), run_steps(twin, twin_env, 60)
    stored = agent.buffer.data["obs"][0, :60]
    expected = np.mean([np.abs(agent.q_values(obs, explore=False)) for obs in stored])
    assert agent.diagnostics()["mean_abs_q"] == pytest.approx(expected, rel=1e-5)
    then = run_steps(agent, env, 60), run_steps(twin, twin_env, 60)
    np.testing.assert_array_equal(*first)
    np.testing.assert_array_equal(*then)  # logging drew no random number


@pytest.mark.parametrize("algorithm", ["ge", "dqn"])
def test_the_training_log_entry_has_each_hidden_layers_share_of_dead_units(algorithm):
    agent, env = chain_agent(algorithm, learning_starts=50)
    assert np.isnan(agent.diagnostics()["dead_units_1"])  # nothing stored yet
    run_steps(agent, env, 300)
    x = torch.from_numpy(agent.buffer.data["obs"][0, :300])
    entry, suffix = agent.diagnostics(), "_mu" if algorithm == "ge" else ""
    for layer, params in enumerate(agent.online.cached_params()[0][:2]):
        x = torch.relu(x @ params["weight" + suffix][0] + params["bias" + suffix][0])
        dead = (x <= 0).all(dim=0).double().mean()  # the units no stored state turns on
        assert entry[f"dead_units_{layer}"] == pytest.approx(float(dead), abs=1e-12)
    assert "dead_units_2" not in entry  # the output layer has no ReLU
    assert 0 < entry["dead_units_0"] + entry["dead_units_1"] < 2


def test_a_training_log_unpickled_from_an_earlier_checkpoint_recomputes_its_kept_values():
    import pickle

    agent, env = chain_agent("ge", learning_starts=50)
    run_steps(agent, env, 60)
    expected = agent.diagnostics()
    key, (mean_abs_q, _) = agent.log._values
    agent.log._values = key, mean_abs_q  # what an earlier version kept: the mean |Q| alone
    agent.log = pickle.loads(pickle.dumps(agent.log))
    entry = agent.diagnostics()
    assert entry["mean_abs_q"] == expected["mean_abs_q"]
    assert entry["dead_units_1"] == expected["dead_units_1"]


def test_each_seed_of_a_batch_logs_the_mean_abs_q_it_would_log_alone():
    from tests.ge_agents.helpers import run_lockstep

    _, batch = run_lockstep("ge", [0, 1, 2], 80, {"learning_starts": 50})
    logged = [batch.diagnostics(i) for i in range(3)]
    entries = [entry["mean_abs_q"] for entry in logged]
    for i, seed in enumerate([0, 1, 2]):
        _, alone = run_lockstep("ge", [seed], 80, {"learning_starts": 50})
        own = alone.diagnostics(0)
        assert entries[i] == pytest.approx(own["mean_abs_q"], rel=1e-6)
        assert logged[i]["dead_units_1"] == own["dead_units_1"]
    assert len(set(entries)) == 3


def test_the_logged_mean_abs_q_follows_every_step_and_a_load(tmp_path):
    agent, env = chain_agent("ge", learning_starts=50)
    run_steps(agent, env, 60)
    agent.save(tmp_path / "seed-0.pt")
    other, other_env = chain_agent("ge", learning_starts=50, seed=1)
    run_steps(other, other_env, 60)
    first = other.diagnostics()["mean_abs_q"]
    assert other.diagnostics()["mean_abs_q"] == first  # nothing moved: the same entry
    other.load(tmp_path / "seed-0.pt")  # the same step counts, another network
    loaded = other.diagnostics()["mean_abs_q"]
    assert loaded != first
    run_steps(other, other_env, 1)
    assert other.diagnostics()["mean_abs_q"] != loaded


def saved_without(agent, tmp_path, *fields):
    """The path of ``agent`` saved as a version before ``fields`` existed would have saved it."""
    agent.save(tmp_path / "agent.pt")
    state = torch.load(tmp_path / "agent.pt", weights_only=True)
    for field in fields:
        del state["config"][field]
    path = tmp_path / f"without-{'-'.join(fields)}.pt"
    torch.save(state, path)
    return path


def test_a_file_saved_before_target_action_existed_loads_others_with_missing_fields_do_not(
    tmp_path,
):
    agent, _ = chain_agent("ge")
    older = saved_without(agent, tmp_path, "target_action")
    restored, _ = chain_agent("ge")
    restored.load(older)
    # older still: its noisynet meant another layer
    oldest = saved_without(agent, tmp_path, "target_action", "head_hidden_layer")
    with pytest.raises(ValueError, match="other config values: head_hidden_layer: 'missing'"):
        restored.load(oldest)


def test_a_file_saved_when_ge_drew_theta_every_step_loads_so_and_names_the_field_otherwise(
    tmp_path,
):
    from ge_agents import load_agent

    agent, _ = chain_agent("ge", resample="step")  # what files before the hold recorded
    agent.save(tmp_path / "step.pt")
    assert load_agent(tmp_path / "step.pt").config.resample == "step"
    default, _ = chain_agent("ge")
    assert default.config.resample == 10
    with pytest.raises(ValueError, match="other config values: resample: 'step' != 10$"):
        default.load(tmp_path / "step.pt")


def test_a_file_saved_when_every_layer_had_one_prior_loads_so_and_names_the_field_otherwise(
    tmp_path,
):
    from ge_agents import load_agent

    agent, _ = chain_agent("ge", hidden_prior_scale=None)  # every layer's prior prior_scale's
    older = saved_without(agent, tmp_path, "hidden_prior_scale")
    restored = load_agent(older)
    assert restored.config.hidden_prior_scale is None
    assert torch.equal(restored.online.prior_precision, agent.online.prior_precision)
    default, _ = chain_agent("ge")
    with pytest.raises(ValueError, match="other config values: hidden_prior_scale: None != 0.3$"):
        default.load(older)


@pytest.mark.parametrize(
    "algorithm, config", [("dqn", {}), ("noisynet", {}), ("ge", {"prior_scale": None})]
)
def test_older_files_of_agents_without_a_gaussian_prior_load_into_the_defaults(
    tmp_path, algorithm, config
):
    agent, _ = chain_agent(algorithm, **config)
    older = saved_without(agent, tmp_path, "hidden_prior_scale")  # it did nothing for them
    restored, _ = chain_agent(algorithm, **config)
    restored.load(older)
    assert torch.equal(restored.online.phi, agent.online.phi)
