"""Mechanics checked with networks whose output is known (Dopamine's mock-network idea)."""

import numpy as np
import pytest
import torch

from ge_agents.posteriors import Noise
from tests.ge_agents.helpers import chain_agent, run_steps


def params(module):
    return [p.detach().clone() for p in module.parameters()]


def same(a, b):
    return all(torch.equal(x, y) for x, y in zip(a, b, strict=True))


def test_target_is_copied_exactly_every_target_update_period_steps():
    agent, env = chain_agent("dqn", learning_starts=10, target_update_period=25)
    obs, _ = env.reset(seed=0)
    synced_at = []
    for step in range(1, 101):
        action = agent.act(obs)
        next_obs, reward, terminated, truncated, _ = env.step(action)
        agent.observe(obs, action, reward, next_obs, terminated, truncated)
        before = params(agent.target)
        agent.update()
        if not same(before, params(agent.target)):
            synced_at.append(step)
            assert same(params(agent.online), params(agent.target))
        obs = env.reset()[0] if terminated or truncated else next_obs
    assert synced_at == [25, 50, 75, 100]


@pytest.mark.parametrize(
    "algorithm, noise",
    [
        ("noisynet", "independent"),
        ("noisynet", "factorized"),
        ("noisynet", "ge"),
        ("ge", "independent"),
    ],
)
def test_weights_are_resampled_at_each_act_and_the_mean_without_exploring(algorithm, noise):
    agent, env = chain_agent(algorithm, noise=noise, resample="step")
    obs, _ = env.reset(seed=0)
    explored = [agent.q_values(obs) for _ in range(3)]
    assert not np.allclose(explored[0], explored[1]) and not np.allclose(explored[1], explored[2])
    greedy = [agent.q_values(obs, explore=False) for _ in range(2)]
    np.testing.assert_array_equal(greedy[0], greedy[1])
    x = torch.as_tensor(obs).reshape(1, 1, -1)
    mean = agent.online(x, Noise.MEAN, agent.generators)[0, 0, 0].detach().numpy()
    np.testing.assert_array_equal(greedy[0], mean)


def test_mean_network_is_the_known_linear_function_of_its_mu():
    agent, env = chain_agent("ge", hidden_sizes=())
    phi = agent.online.params()[0][0]
    with torch.no_grad():
        phi["weight_mu"].copy_(torch.arange(20.0).reshape(1, 10, 2))
        phi["bias_mu"].copy_(torch.tensor([[[0.5, -0.5]]]))
    obs = np.zeros(10, dtype=np.float32)
    obs[:3] = 1
    expected = np.arange(20.0).reshape(10, 2)[:3].sum(axis=0) + [0.5, -0.5]
    np.testing.assert_allclose(agent.q_values(obs, explore=False), expected)
    assert agent.act(obs, explore=False) == 1


def redraws(agent, obs, steps: int, episode_ends_after: int | None = None) -> list[bool]:
    """After each of ``steps`` observed steps, whether the acting values changed (a new theta)."""
    draws = [agent.q_values(obs)]
    for step in range(1, steps + 1):
        agent.observe(obs, 0, 0.0, obs, False, step == episode_ends_after)
        draws.append(agent.q_values(obs))
    return [not np.array_equal(a, b) for a, b in zip(draws, draws[1:], strict=False)]


@pytest.mark.parametrize(
    "algorithm, hold", [("ge", 10), ("ge-categorical", 10), ("noisynet", "step")]
)
def test_by_default_ge_holds_theta_10_steps_and_noisynet_draws_it_every_step(algorithm, hold):
    agent, env = chain_agent(algorithm, learning_starts=10**6)
    assert agent.config.resample == hold  # resolved from the config's None
    changed = redraws(agent, env.reset(seed=0)[0], 12)
    expected = [True] * 12 if hold == "step" else [step % 10 == 0 for step in range(1, 13)]
    assert changed == expected


def test_resample_episode_holds_theta_within_an_episode_and_redraws_at_its_end():
    agent, env = chain_agent("ge", resample="episode", learning_starts=10**6)
    obs, _ = env.reset(seed=0)
    first = agent.q_values(obs)
    np.testing.assert_array_equal(agent.q_values(obs), first)
    agent.observe(obs, 0, 0.0, obs, False, False)
    np.testing.assert_array_equal(agent.q_values(obs), first)
    agent.observe(obs, 0, 0.0, obs, False, True)  # the episode ends
    assert not np.allclose(agent.q_values(obs), first)


def test_resample_k_holds_theta_for_k_steps_of_an_episode_and_redraws_at_its_start():
    agent, env = chain_agent("ge", resample=3, learning_starts=10**6)
    # the episode ends after step 5: a fresh theta and count
    changed = redraws(agent, env.reset(seed=0)[0], 7, episode_ends_after=5)
    # redrawn after step 3 (held for 3 steps) and step 5 (the episode's end); 6, 7 hold
    assert changed == [False, False, True, False, True, False, False]


def test_resample_k_is_per_seed_in_a_lockstep_batch():
    import gymnasium as gym

    from ge_agents import make_agent

    env = gym.make("ChainMDP-v0", n=10)
    agent = make_agent(
        "ge",
        env.observation_space,
        env.action_space,
        {"resample": 2, "learning_starts": 10**6},
        seed=[0, 1],
    )
    obs = np.stack([env.reset(seed=0)[0]] * 2)
    before = agent.q_values(obs)
    agent.observe(obs, [0, 0], [0.0, 0.0], obs, [False, False], [True, False])  # seed 0 ends
    after = agent.q_values(obs)
    assert not np.array_equal(after[0], before[0]) and np.array_equal(after[1], before[1])
    agent.observe(obs, [0, 0], [0.0, 0.0], obs, [False, False], [False, False])
    again = agent.q_values(obs)  # seed 1 has held 2 steps, seed 0 one step of its episode
    assert np.array_equal(again[0], after[0]) and not np.array_equal(again[1], after[1])


def test_bdqn_head_is_fixed_within_an_episode_and_redrawn_at_its_end():
    agent, env = chain_agent("bdqn", learning_starts=10**6)
    obs, _ = env.reset(seed=0)
    heads = []
    for _ in range(30):
        head = int(agent.acting.heads[0])
        for step in range(5):
            q_all = agent.online(torch.as_tensor(obs).reshape(1, 1, -1), Noise.MEAN, None)[0, 0]
            np.testing.assert_array_equal(agent.q_values(obs), q_all[head].detach().numpy())
            agent.observe(obs, 0, 0.0, obs, False, step == 4)
            if step < 4:
                assert agent.acting.heads[0] == head
        heads.append(head)
    assert len(set(heads)) > 5  # redrawn from 10 heads
    np.testing.assert_allclose(
        agent.q_values(obs, explore=False), q_all.mean(dim=0).detach().numpy(), rtol=1e-6
    )


def test_bdqn_masks_are_bernoulli_with_mask_prob():
    agent, env = chain_agent("bdqn", learning_starts=10**6, mask_prob=0.5)
    run_steps(agent, env, 2000)
    masks = agent.buffer.data["mask"][0, : len(agent.buffer)]
    assert masks.shape == (2000, 10)
    assert abs(masks.mean() - 0.5) < 4 * np.sqrt(0.25 / masks.size)


def test_epsilon_greedy_explores_at_rate_epsilon():
    agent, env = chain_agent("dqn", hidden_sizes=(), epsilon=0.1)
    phi = agent.online.params()[0][0]
    with torch.no_grad():  # Q(s, .) = (0, 1) everywhere: the greedy action is always 1
        phi["weight"].zero_()
        phi["bias"].copy_(torch.tensor([[[0.0, 1.0]]]))
    obs, _ = env.reset(seed=0)
    steps = 20_000
    non_greedy = np.mean([agent.act(obs) == 0 for _ in range(steps)])
    # A random action is uniform over both actions, so it is non-greedy half of the time.
    rate = 0.1 / 2
    assert abs(non_greedy - rate) < 4 * np.sqrt(rate * (1 - rate) / steps)
    assert all(agent.act(obs, explore=False) == 1 for _ in range(100))
