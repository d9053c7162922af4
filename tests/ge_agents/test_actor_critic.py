"""DDPG with randomized critics: acting, the actor's sampled critic, soft targets, the GE loss."""

import gymnasium as gym
import numpy as np
import pytest
import torch

import ge_envs  # noqa: F401
from ge_agents import make_agent
from ge_agents.posteriors import Noise
from ge_agents.returns import GaussianReturn
from tests.ge_agents.helpers import run_lockstep

ACTOR_CRITICS = ("ddpg", "ddpg-noisynet", "ddpg-ge")
NOISES = ("independent", "factorized", "ge")
BOX = gym.spaces.Box(-1.0, 1.0, (3,), np.float32)
ACTIONS = gym.spaces.Box(np.array([-2.0, 0.0], np.float32), np.array([1.0, 3.0], np.float32))


def agent_for(algorithm, seed=0, **config):
    return make_agent(algorithm, BOX, ACTIONS, {"learning_starts": 8, **config}, seed=seed)


def feed(agent, steps, seed=0):
    """Random transitions into an unbatched agent, one update after each."""
    rng = np.random.default_rng(seed)
    obs = rng.uniform(-1, 1, 3).astype(np.float32)
    for t in range(steps):
        action = agent.act(obs)
        next_obs = rng.uniform(-1, 1, 3).astype(np.float32)
        agent.observe(obs, action, float(rng.random() < 0.1), next_obs, t % 7 == 6, False)
        agent.update()
        obs = next_obs


def policy(agent, obs):
    params = agent.actor.cached_params()
    return agent.policy(agent.actor, params, torch.as_tensor(obs).reshape(1, 1, -1))[0, 0].numpy()


def test_ddpg_adds_action_noise_and_acts_with_pi_when_not_exploring():
    agent, obs = agent_for("ddpg"), np.full(3, 0.5, np.float32)
    explored = np.stack([agent.act(obs) for _ in range(20)])
    assert not np.allclose(explored, policy(agent, obs))
    np.testing.assert_array_equal(agent.act(obs, explore=False), policy(agent, obs))
    assert explored.std(axis=0).min() > 0.01


@pytest.mark.parametrize("algorithm", ["ddpg-noisynet", "ddpg-ge"])
def test_randomized_critics_act_with_pi_itself(algorithm):
    agent = agent_for(algorithm)
    feed(agent, 30)
    obs = np.full(3, 0.5, np.float32)
    np.testing.assert_array_equal(agent.act(obs), policy(agent, obs))


@pytest.mark.parametrize("algorithm", ACTOR_CRITICS)
def test_actions_stay_inside_asymmetric_bounds(algorithm):
    agent = agent_for(algorithm, action_noise=5.0)
    for scale in (0.0, 1.0, 1e4):
        obs = np.full(3, scale, np.float32)
        for explore in (True, False):
            action = agent.act(obs, explore)
            assert action.shape == (2,) and action.dtype == np.float32
            assert np.all(action >= ACTIONS.low) and np.all(action <= ACTIONS.high), action


@pytest.mark.parametrize("algorithm", ["ddpg-noisynet", "ddpg-ge"])
def test_each_actor_update_follows_a_freshly_sampled_critic(algorithm):
    agent = agent_for(algorithm)
    feed(agent, 10)
    held = []
    for _ in range(3):
        feed(agent, 1)
        held.append(torch.cat([eps.flatten() for eps in agent.online.layers[0].buffers()]))
    assert not torch.equal(held[0], held[1]) and not torch.equal(held[1], held[2])


def test_ddpg_actor_loss_reads_the_critic_mean():
    # A Dirac critic has one theta: the held pass is the plain pass.
    agent = agent_for("ddpg")
    obs = torch.rand(1, 5, 3, generator=torch.Generator().manual_seed(0))
    with torch.no_grad():
        action = agent.policy(agent.actor, agent.actor.cached_params(), obs)
        q = agent.online.q(
            agent.online.cached_params(), torch.cat([obs, action], -1), Noise.MEAN, None
        )
        torch.testing.assert_close(agent.actor_loss(obs), -q.mean(dim=(1, 2, 3)))


def test_soft_update_matches_its_formula_on_hand_made_parameters():
    agent = agent_for("ddpg-ge", tau=0.25)
    with torch.no_grad():
        for net, value in ((agent.online, 1.0), (agent.actor, -2.0)):
            net.phi.fill_(value)
        for net, value in ((agent.target, 3.0), (agent.actor_target, 4.0)):
            net.phi.fill_(value)
    agent.soft_update()
    torch.testing.assert_close(agent.target.phi, torch.full_like(agent.target.phi, 2.5))
    torch.testing.assert_close(
        agent.actor_target.phi, torch.full_like(agent.actor_target.phi, 2.5)
    )


def test_ge_critic_loss_is_the_value_learners_ge_loss_on_the_same_tensors():
    agent = agent_for("ddpg-ge", seed=[3, 4])
    for t in range(40):
        obs = np.random.default_rng(t).uniform(-1, 1, (2, 3)).astype(np.float32)
        agent.observe(obs, agent.act(obs), [0.0, 1.0], obs[::-1], [t % 5 == 0] * 2, [False] * 2)
    batch = agent._sample()
    noise = agent._step_noise(agent.config.batch_size)
    with torch.no_grad():
        critic = agent.online.params()
        inputs = torch.cat([batch["obs"], batch["action"]], -1)
        q = agent.online.q(critic, inputs, Noise.SAMPLE, None, noise.online)[..., 0]
        next_action = agent.policy(
            agent.actor_target, agent.actor_target.params(), batch["next_obs"]
        )
        next_inputs = torch.cat([batch["next_obs"], next_action], -1)
        next_q = agent.target.q(
            agent.target.params(), next_inputs, Noise.SAMPLE, None, noise.target
        )[..., 0]
        sigma = agent.config.sigma
        target = batch["reward"][..., None] + agent.config.gamma * (
            1 - batch["terminated"][..., None]
        ) * (next_q + sigma * noise.returns)
        expected = GaussianReturn(sigma).loss(
            q, target, batch["mask"], agent.online.neg_kl(critic), 1 / len(agent.buffer)
        )
    torch.testing.assert_close(agent.loss(batch, noise), expected)
    hand_loss, hand_grad = agent.loss_and_gradient(batch, noise)
    torch.testing.assert_close(hand_loss, expected)
    phi = agent.online.phi
    (autograd,) = torch.autograd.grad(agent.loss(batch, noise).sum(), phi)
    torch.testing.assert_close(hand_grad, autograd, rtol=1e-4, atol=1e-6)


@pytest.mark.parametrize("algorithm", ACTOR_CRITICS)
def test_lockstep_seed_matches_the_seed_trained_alone(algorithm):
    steps = 150  # on InvertedPendulum-v5, the task_env of the ddpg family
    config = {"learning_starts": 20}

    (_, alone), (_, batch) = (run_lockstep(algorithm, s, steps, config) for s in ([5], [2, 5]))
    for name in ("online", "target", "actor", "actor_target"):
        assert torch.equal(getattr(alone, name).phi[0], getattr(batch, name).phi[1]), name


@pytest.mark.parametrize("algorithm", ACTOR_CRITICS)
def test_save_and_load_restore_actor_and_critic(algorithm, tmp_path):
    agent = agent_for(algorithm)
    feed(agent, 20)
    agent.save(tmp_path / "a.pt")
    other = agent_for(algorithm, seed=9)
    other.load(tmp_path / "a.pt")
    obs = np.full(3, 0.3, np.float32)
    np.testing.assert_array_equal(other.act(obs, explore=False), agent.act(obs, explore=False))
    np.testing.assert_array_equal(other.act(obs), agent.act(obs))  # the noise streams too
    for name in ("online", "target", "actor", "actor_target"):
        assert torch.equal(getattr(agent, name).phi, getattr(other, name).phi), name


def test_spaces_that_do_not_fit_are_refused_with_the_argument_named():
    with pytest.raises(ValueError, match="action_space must be a one-dimensional"):
        make_agent("ddpg", BOX, gym.spaces.Discrete(2))
    with pytest.raises(ValueError, match="finite bounds"):
        make_agent("ddpg-ge", BOX, gym.spaces.Box(-np.inf, np.inf, (1,)))
    with pytest.raises(ValueError, match="action_space must be gymnasium.spaces.Discrete"):
        make_agent("ge", BOX, ACTIONS)


@pytest.mark.parametrize(
    "algorithm, noise",
    [("ddpg", "independent"), *(("ddpg-noisynet", n) for n in NOISES), ("ddpg-ge", "independent")],
)
def test_hand_derived_actor_gradient_matches_autograd_through_the_held_critic(algorithm, noise):
    agent = agent_for(algorithm, seed=[0, 1], noise=noise)
    agent.online.resample(torch.arange(2), agent.generators)
    obs = torch.rand(2, 16, 3, generator=torch.Generator().manual_seed(0)) * 4 - 2
    (expected,) = torch.autograd.grad(agent.actor_loss(obs).sum(), agent.actor.phi)
    torch.testing.assert_close(agent.actor_gradient(obs), expected, rtol=1e-4, atol=1e-7)
