"""The baselines as their papers define them: NoisyNet (Fortunato et al. 2018) and Bootstrapped
DQN (Osband et al. 2016), and the options that keep the earlier forms exactly."""

import hashlib
import math

import numpy as np
import pytest
import torch

from ge_agents.posteriors import GroupedLinear, IndependentLinear, Noise
from tests.ge_agents.helpers import chain_agent, small_float64_agent, task_agent

LR = 1e-3


# ---- NoisyNet ------------------------------------------------------------------------------


def step_q(agent, obs):
    """Online and target Q (S, B, A) of ``obs`` under one gradient step's fresh draws."""
    noise = agent._step_noise(obs.shape[1])
    online = agent.online.sample_forward(obs, noise.online)[0][:, :, 0]
    target = agent.target.q(agent.target.cached_params(), obs, Noise.SAMPLE, None, noise.target)
    return online, target[:, :, 0]


def test_noisynet_uses_one_theta_per_forward_pass_of_a_training_minibatch():
    agent, env = chain_agent("noisynet")
    obs = torch.as_tensor(env.reset(seed=0)[0]).expand(1, 8, -1)  # 8 identical observations
    first_online, first_target = step_q(agent, obs)
    second_online, _ = step_q(agent, obs)
    for q in (first_online, first_target, second_online):
        assert torch.equal(q, q[:, :1].expand_as(q))  # one theta for the whole minibatch
    assert not torch.equal(first_online[0, 0], second_online[0, 0])  # a fresh one per pass
    assert torch.equal(agent.online.phi, agent.target.phi)  # the same q, each its own draw:
    assert not torch.equal(first_online[0, 0], first_target[0, 0])


def test_noisynet_with_ge_noise_draws_a_theta_per_minibatch_element():
    agent, env = chain_agent("noisynet", noise="ge")
    obs = torch.as_tensor(env.reset(seed=0)[0]).expand(1, 8, -1)
    online, _ = step_q(agent, obs)
    assert len({tuple(row.tolist()) for row in online[0]}) == 8


def test_noisynet_means_start_within_sqrt_3_over_fan_in_and_span_most_of_it():
    agent, _ = chain_agent("noisynet", n=50)
    locs = agent.online.params()[0]
    for layer, loc in zip(agent.online.layers, locs, strict=True):
        assert isinstance(layer, IndependentLinear)
        bound = math.sqrt(3 / layer.in_features)
        mu = torch.cat([loc["weight_mu"].flatten(), loc["bias_mu"].flatten()]).detach()
        assert mu.abs().max() <= bound * (1 + 1e-6)
        assert mu.abs().max() > 0.95 * bound
        assert mu.std() == pytest.approx(bound / math.sqrt(3), rel=0.1)  # uniform's std


def test_noisynet_sigmas_start_at_0_017_exactly_and_are_stored_as_sigma():
    agent, _ = chain_agent("noisynet")
    assert agent.online.scale_transform is None  # phi holds sigma itself, not rho
    sigmas = agent.online.phi[0, sum(agent.online.loc_sizes) :][: sum(agent.online.scale_sizes)]
    assert torch.equal(sigmas, torch.full_like(sigmas, 0.017))


def first_step_of_sigma(noise):
    """|change| of every sigma in the first Adam step (at LR), where it moved, and rho."""
    agent, env = chain_agent("noisynet", learning_starts=100, noise=noise)
    before = agent.online.cached_params()[2].clone()
    obs, _ = env.reset(seed=0)
    for _ in range(100):  # the 100th step takes the first gradient step
        action = agent.act(obs)
        next_obs, reward, terminated, truncated, _ = env.step(action)
        agent.observe(obs, action, reward, next_obs, terminated, truncated)
        agent.update()
        obs = env.reset()[0] if terminated or truncated else next_obs
    assert agent.updates == 1
    change = (agent.online.cached_params()[2] - before).abs()
    return change[change > 0], agent.config.rho


def test_noisynet_sigma_moves_by_about_the_learning_rate_per_adam_step():
    fortunato, rho = first_step_of_sigma("independent")
    ge, _ = first_step_of_sigma("ge")
    slowdown = torch.sigmoid(torch.tensor(rho)).item()  # d softplus(rho) / d rho at 0.017
    assert float(fortunato.median()) == pytest.approx(LR, rel=0.05)
    assert float(ge.median()) == pytest.approx(slowdown * LR, rel=0.05)
    assert 1 / slowdown == pytest.approx(59, rel=0.02)


def test_noisynet_rho_sets_the_initial_sigma_so_a_rho_grid_is_a_grid_of_initial_widths():
    agent, _ = chain_agent("noisynet", rho=-1.0)
    sigmas = agent.online.params()[1][0]["weight_sigma"]
    assert torch.equal(sigmas, torch.full_like(sigmas, math.log1p(math.exp(-1.0))))


# Fingerprints of 300 steps (learning from step 50) of seed 3 on its task_env, recorded before
# Fortunato's layer became the default, when ``noisynet`` was GE's layer and Bootstrapped DQN's
# heads were linear: sha256 of the actions, of the losses and of the final phi, and the greedy
# action values in hex (torch 2.13.0 CPU, one thread). The kernels' bits differ from one CPU to
# another, so each machine the project has run on has its recording: the first as recorded
# when the option was made, the second by running that earlier commit (8b370bf^) on an AVX2
# AMD EPYC. The option must give one machine's bits exactly.
BEFORE = {
    ("noisynet", "noise", "ge"): [
        (
            "e62b1d72e5ef86e121c02eec129136eb3565d398995394a3e45d917115855510",
            "b9900ddab70048b44d42cba5709782effa93795135d12569efcb0d31aa8a8211",
            "11126235fe749c8f28d0387651250c901daa7c6a1c3d13100f78b665f9ea96c7",
            ["0x1.a1d6b20000000p-4", "0x1.9b3f3a0000000p+1"],
        ),
        (
            "e62b1d72e5ef86e121c02eec129136eb3565d398995394a3e45d917115855510",
            "e489e18c36bac1aac370d68c6794e1608db6d7d922681d0c2286a8fd9242e82c",
            "fb10ccd853c98971a8825480d337585245ece16594024fc5add4d5becd03fbb8",
            ["0x1.a1d6940000000p-4", "0x1.9b3f3a0000000p+1"],
        ),
    ],
    ("bdqn", "head_hidden_layer", False): [
        (
            "9331f1027e80657db9f5d440713497b4cc7938f104adefa92ab364567f1eeae6",
            "7dca0df418e93620ed1654ad365f2aaceb8db21659360bdddd1b989886c53d88",
            "114a2ba33a3aa01ba812aabb2891ccef6ad37fc3857865b5bb56d421ddd1a6f5",
            ["0x1.7748940000000p-7", "0x1.7e3c1e0000000p+1"],
        ),
        (
            "9331f1027e80657db9f5d440713497b4cc7938f104adefa92ab364567f1eeae6",
            "7dca0df418e93620ed1654ad365f2aaceb8db21659360bdddd1b989886c53d88",
            "114a2ba33a3aa01ba812aabb2891ccef6ad37fc3857865b5bb56d421ddd1a6f5",
            ["0x1.7748400000000p-7", "0x1.7e3c1c0000000p+1"],
        ),
    ],
    ("ddpg-noisynet", "noise", "ge"): [
        (
            "4c0e0338ddb275413b497629fb975b9d9b5a158e52d8d2cfe7d934ff655685e3",
            "09333908e4afa554c71570a68f2507077b589e416fb616c009de50cbf29cdec5",
            "50304a215efea260ecdeb134b06476f574414d9f08296df1d9a6dd2f5d91a7e9",
            None,
        ),
        (
            "07e9897dd5baa722dd961ef51a7f0c5e826dbafde18f817ab7c5ef6cec8dbbcd",
            "a0000fbde2284c79caa9fe51be5700e6dc0562ce65c8b2012deb899e8f733cb6",
            "233fc5a8569d5fa88ccb2334bac7789c0d4140b4a2cbce1a67726ee451ee87f4",
            None,
        ),
    ],
}


def sha256(values, dtype=np.float64) -> str:
    return hashlib.sha256(np.asarray(values, dtype=dtype).tobytes()).hexdigest()


@pytest.mark.skipif(torch.__version__ != "2.13.0+cpu", reason="bits recorded with torch 2.13.0")
@pytest.mark.parametrize("key", list(BEFORE), ids=lambda k: f"{k[0]}-{k[1]}={k[2]}")
def test_the_option_keeping_the_earlier_form_gives_the_earlier_numbers_bit_for_bit(key):
    algorithm, field, value = key
    agent, env = task_agent(algorithm, seed=3, learning_starts=50, **{field: value})
    obs, _ = env.reset(seed=3)
    actions, losses = [], []
    for _ in range(300):
        action = agent.act(obs)
        next_obs, reward, terminated, truncated, _ = env.step(action)
        agent.observe(obs, action, reward, next_obs, terminated, truncated)
        stats = agent.update()
        losses += [stats["loss"]] if "loss" in stats else []
        actions.append(action)
        obs = env.reset()[0] if terminated or truncated else next_obs
    phi = agent.online.phi.detach().numpy()
    greedy = None
    if algorithm != "ddpg-noisynet":  # a critic's values need an action
        greedy = [float(q).hex() for q in agent.q_values(obs, explore=False)]
    found = (sha256(actions), sha256(losses), sha256(phi, np.float32), greedy)
    assert found in BEFORE[key]


# ---- Bootstrapped DQN ----------------------------------------------------------------------


def head_values(agent, obs):
    """Every head's action values (K, A) of one observation, under phi."""
    x = torch.as_tensor(obs).reshape(1, 1, -1)
    return agent.online.q(agent.online.params(), x, Noise.MEAN, None)[0, 0].detach()


def test_bdqn_heads_each_own_a_hidden_layer_on_a_shared_torso():
    agent, env = chain_agent("bdqn")
    torso, hidden, output = agent.online.layers
    K, H = agent.num_heads, agent.config.hidden_sizes[-1]
    assert (torso.in_features, torso.out_features) == (10, 100)
    assert (hidden.in_features, hidden.out_features) == (100, K * H)
    assert isinstance(output, GroupedLinear) and output.groups == K
    obs, _ = env.reset(seed=0)
    before = head_values(agent, obs)
    locs = agent.online.params()[0]
    with torch.no_grad():  # move head 3's hidden units alone: only head 3's values change
        locs[1]["bias"][0, 0, 3 * H : 4 * H] += 1.0
    after = head_values(agent, obs)
    changed = (after != before).any(dim=1)
    assert changed.tolist() == [k == 3 for k in range(K)]
    with torch.no_grad():  # the torso moves every head
        locs[0]["bias"] += 1.0
    assert (head_values(agent, obs) != after).any(dim=1).all()


def test_bdqn_heads_start_different():
    agent, env = chain_agent("bdqn")
    q = head_values(agent, env.reset(seed=0)[0])
    assert len({tuple(row.tolist()) for row in q}) == agent.num_heads
    hidden = agent.online.params()[0][1]["weight"][0].unflatten(1, (agent.num_heads, -1))
    assert all(not torch.equal(hidden[:, 0], hidden[:, k]) for k in range(1, agent.num_heads))


def test_bdqn_linear_heads_option_keeps_one_linear_layer_per_head():
    agent, _ = chain_agent("bdqn", head_hidden_layer=False)
    sizes = [(layer.in_features, layer.out_features) for layer in agent.online.layers]
    assert sizes == [(10, 100), (100, 100), (100, 2 * agent.num_heads)]
    assert not any(isinstance(layer, GroupedLinear) for layer in agent.online.layers)


def test_bdqn_gradient_is_the_mean_over_the_head_transition_pairs_that_train():
    """The torso's included: the sum of what the heads pass back, K times Osband et al.'s
    1/K-scaled torso gradient, which under Adam takes the same steps (learner, deviation 5)."""
    agent, batch, noise = small_float64_agent("bdqn")
    mask = torch.zeros_like(batch["mask"])
    mask[:, 0, :4] = 1  # transition 0 trains heads 0-3, transition 1 heads 2-5, the rest head 7
    mask[:, 1, 2:6] = 1
    mask[:, 2:, 7] = 1
    batch["mask"] = mask
    _, gradient = agent.loss_and_gradient(batch, noise)
    gradient = gradient.clone()
    target = agent._td_target(batch, noise)
    params = agent.online.params()
    q_all = agent.online.q(params, batch["obs"], Noise.SAMPLE, None, noise.online)
    q = agent._taken(q_all, agent._action_index(batch))  # (S, B, K)
    for s in range(mask.shape[0]):
        pairs = mask[s].nonzero().tolist()
        per_pair = [
            torch.autograd.grad(
                (q[s, b, k] - target[s, b, k]) ** 2, agent.online.phi, retain_graph=True
            )[0][s]
            for b, k in pairs
        ]
        torch.testing.assert_close(gradient[s], torch.stack(per_pair).mean(dim=0))
    heads = agent.online.split(gradient).locs[2]  # the heads' output layer
    weight = heads["weight"].abs().sum(dim=(2, 3))  # (S, K)
    bias = heads["bias"].unflatten(-1, (agent.num_heads, -1)).abs().sum(dim=(1, 3))
    assert bias[:, [0, 1, 2, 3, 4, 5, 7]].min() > 0
    for untrained in (weight, bias):  # heads that train on no transition get no gradient
        assert untrained[:, [6, 8, 9]].max() == 0


def test_grouped_layers_held_weights_are_the_block_diagonal_of_its_blocks():
    layer = GroupedLinear(6, 4, num_seeds=2, groups=2)
    generator = torch.Generator().manual_seed(0)
    loc = {
        name: torch.stack([layer.initial(name, generator, 0.0) for _ in range(2)])
        for name in layer.loc_shapes()
    }
    x = torch.randn(2, 5, 6, generator=generator)
    weight, bias = layer.held_weights(loc, {})
    torch.testing.assert_close(torch.baddbmm(bias, x, weight), layer(loc, {}, x, Noise.MEAN, None))
    assert torch.equal(weight[:, :3, 2:], torch.zeros(2, 3, 2))
