"""FusedAdam is torch.optim.Adam(fused=True): the same bits, the same file, without torch._dynamo."""

import subprocess
import sys

import torch

from ge_agents.optimizers import FusedAdam


def gradients(steps=5, shape=(3, 64), seed=0):
    generator = torch.Generator().manual_seed(seed)
    return [torch.randn(shape, generator=generator) for _ in range(steps)]


def stepped(optimizer, phi, grads, rates=None):
    for grad in grads:
        phi.grad = grad
        optimizer.step() if rates is None else optimizer.step(rates)
    return phi.detach().clone()


def test_fused_adam_steps_phi_to_torch_adams_bits_and_writes_its_state_dict():
    ours, theirs = (torch.nn.Parameter(torch.linspace(-1, 1, 192).view(3, 64)) for _ in range(2))
    torch_adam = torch.optim.Adam([theirs], lr=1e-3, fused=True)
    fused = FusedAdam(ours, 1e-3)
    assert torch.equal(stepped(fused, ours, gradients()), stepped(torch_adam, theirs, gradients()))
    mine, torch_state = fused.state_dict(), torch_adam.state_dict()
    assert mine["param_groups"] == torch_state["param_groups"]
    assert mine["state"].keys() == torch_state["state"].keys() == {0}
    for key, value in torch_state["state"][0].items():
        assert (
            torch.equal(mine["state"][0][key], value)
            and mine["state"][0][key].dtype == value.dtype
        )


def test_a_state_dict_of_either_loads_into_the_other_and_steps_on_alike():
    start = torch.linspace(-1, 1, 192).view(3, 64)
    ours, theirs = torch.nn.Parameter(start.clone()), torch.nn.Parameter(start.clone())
    torch_adam = torch.optim.Adam([theirs], lr=1e-3, fused=True)
    stepped(torch_adam, theirs, gradients(seed=1))
    fused = FusedAdam(ours, 0.5)  # the loaded group's lr replaces it
    fused.load_state_dict(torch_adam.state_dict())
    ours.data.copy_(theirs.data)
    later = gradients(seed=2)
    assert torch.equal(stepped(fused, ours, later), stepped(torch_adam, theirs, later))
    again = torch.optim.Adam([torch.nn.Parameter(ours.detach().clone())], lr=0.5, fused=True)
    again.load_state_dict(fused.state_dict())
    assert again.param_groups[0]["lr"] == 1e-3


def test_rows_of_different_step_sizes_step_as_each_row_alone():
    rates = [1e-3, 3e-4, 1e-3]
    batch = torch.nn.Parameter(torch.linspace(-1, 1, 192).view(3, 64))
    result = stepped(FusedAdam(batch, 1e-3), batch, gradients(), rates)
    for row, rate in enumerate(rates):
        alone = torch.nn.Parameter(torch.linspace(-1, 1, 192).view(3, 64)[row : row + 1].clone())
        row_grads = [g[row : row + 1] for g in gradients()]
        assert torch.equal(stepped(FusedAdam(alone, rate), alone, row_grads)[0], result[row])


def test_making_and_stepping_an_agent_does_not_import_torch_dynamo():
    code = (
        "import sys, numpy as np, gymnasium as gym, ge_envs\n"
        "from ge_agents import make_agent\n"
        "env = gym.make('ChainMDP-v0', n=5)\n"
        "agent = make_agent('ge', env.observation_space, env.action_space, {'learning_starts': 1})\n"
        "obs, _ = env.reset(seed=0)\n"
        "for _ in range(3):\n"
        "    agent.observe(obs, agent.act(obs), 0.0, obs, False, False)\n"
        "    agent.update()\n"
        "print(agent.updates, 'torch._dynamo' in sys.modules)"
    )
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert result.stdout.split() == ["3", "False"], result.stdout + result.stderr
