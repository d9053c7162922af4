"""The categorical return: C51's projection, its loss's optimum, and GE-categorical's limit."""

import gymnasium as gym
import numpy as np
import pytest
import torch

import ge_envs  # noqa: F401
from ge_agents import make_agent
from ge_agents.returns import CategoricalReturn, project
from tests.ge_agents.helpers import episodes_to_optimal_greedy, unlucky_seeds

ATOMS = torch.tensor([0.0, 1.0, 2.0, 3.0, 4.0])


@pytest.mark.parametrize(
    "target, expected",
    [
        (1.5, [0, 0.5, 0.5, 0, 0]),  # between two atoms: split by closeness
        (1.25, [0, 0.75, 0.25, 0, 0]),
        (3.0, [0, 0, 0, 1, 0]),  # on an atom: all of it there
        (7.0, [0, 0, 0, 0, 1]),  # beyond v_max: the last atom
        (-3.0, [1, 0, 0, 0, 0]),  # below v_min: the first atom
    ],
)
def test_projection_of_a_point_mass_matches_the_hand_computation(target, expected):
    projected = project(torch.full((5,), target), torch.tensor([1.0, 0, 0, 0, 0]), ATOMS)
    torch.testing.assert_close(projected, torch.tensor(expected, dtype=torch.float32))


def test_projection_of_a_spread_distribution_keeps_total_probability_one():
    probs = torch.softmax(torch.randn(3, 5, generator=torch.Generator().manual_seed(0)), -1)
    projected = project(0.5 + 0.9 * ATOMS, probs, ATOMS)  # r = 0.5, gamma = 0.9
    torch.testing.assert_close(projected.sum(-1), torch.ones(3))
    # the first atom's mass lands at 0.5: half on 0, half on 1
    assert projected[0, 0] >= 0.5 * probs[0, 0] - 1e-6


def test_a_terminal_transitions_target_is_the_reward_alone():
    model = CategoricalReturn(5, 0.0, 4.0)
    next_out = torch.randn(1, 2, 1, 2 * 5)  # (S, B, K, A M): ignored at a terminal
    target = model.td_target(
        torch.tensor([[2.5, 1.0]]), torch.tensor([[1.0, 1.0]]), 0.99, next_out, None
    )
    torch.testing.assert_close(target[0, 0, 0], torch.tensor([0, 0, 0.5, 0.5, 0]))
    torch.testing.assert_close(target[0, 1, 0], torch.tensor([0, 1.0, 0, 0, 0]))


def test_the_losss_optimum_on_a_gaussian_shaped_target_recovers_its_mean():
    # Fit free logits to fixed targets: discretised N(mu, 0.5^2) over 101 atoms on [-5, 5].
    model = CategoricalReturn(101, -5.0, 5.0)
    mu = 1.37
    density = torch.exp(-0.5 * ((model.atoms - mu) / 0.5) ** 2)
    target = (density / density.sum()).expand(1, 8, 1, 101)
    logits = torch.zeros(1, 8, 1, 101, requires_grad=True)
    optimizer = torch.optim.Adam([logits], lr=0.1)
    mask = torch.ones(1, 8, 1)
    for _ in range(500):
        loss, dq, _ = model.loss_and_gradient(logits.detach(), target, mask, None, None)
        logits.grad = dq
        optimizer.step()
    fitted = (torch.softmax(logits.detach(), -1) @ model.atoms).mean()
    assert abs(float(fitted) - mu) < 0.01, float(fitted)


def test_ge_categorical_with_vanishing_widths_and_no_entropy_is_c51():
    env = gym.make("ChainMDP-v0", n=6)
    config = {"num_atoms": 11, "v_min": 0.0, "v_max": 5.0, "learning_starts": 1}
    c51 = make_agent("c51", env.observation_space, env.action_space, config, seed=[0, 1])
    ge = make_agent(
        "ge-categorical",
        env.observation_space,
        env.action_space,
        {**config, "rho": -30.0, "entropy_scale": 0.0},
        seed=[0, 1],
    )
    locs = sum(c51.online.loc_sizes)
    assert torch.equal(c51.online.phi[:, :locs], ge.online.phi[:, :locs])  # the same means
    rng = np.random.default_rng(0)
    for _ in range(40):
        obs = np.eye(6, dtype=np.float32)[rng.integers(0, 6, 2)]
        args = (rng.integers(0, 2, 2), rng.random(2), obs[::-1], rng.random(2) < 0.2)
        for agent in (c51, ge):
            agent.observe(obs, *args, np.zeros(2, bool))
    batch = {k: torch.from_numpy(v) for k, v in ge.buffer.sample(16, ge.rngs).items()}
    c51_loss, c51_grad = c51.loss_and_gradient(batch, c51._step_noise(16))
    c51_grad = c51_grad[:, :locs].clone()
    ge_loss, ge_grad = ge.loss_and_gradient(batch, ge._step_noise(16))
    torch.testing.assert_close(ge_loss, c51_loss, rtol=1e-5, atol=1e-5)
    torch.testing.assert_close(ge_grad[:, :locs], c51_grad, rtol=1e-5, atol=1e-5)


@pytest.mark.slow
@pytest.mark.parametrize("algorithm", ["c51", "ge-categorical"])
def test_categorical_agents_solve_chain_n10_for_2_of_2_unlucky_seeds_within_300_episodes(
    algorithm,
):
    seeds = unlucky_seeds(algorithm, 10, 2)
    solved = episodes_to_optimal_greedy(algorithm, 10, seeds, 300, v_min=0.0, v_max=100.0)
    assert all(v is not None for v in solved.values()), solved
