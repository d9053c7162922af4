r"""Why GE's widths grow: per-layer sigma_theta and the two gradients on rho, through a run.

Trains one GE agent and, after every update, splits the gradient on each rho into the entropy
(or KL) term, computed in closed form, and the data term (the rest of ``phi.grad``). Every
``--every`` updates it prints, per layer, the mean and max sigma_theta, the mean and RMS of each
gradient term over the window, the mean Adam step on rho, and the share of hidden units that no
input activates under the mean theta. Two problems:

- ``zero-targets``: no RL at all: 4-dim N(0, 1) observations, reward 0, ``terminated=True``, so
  every target is exactly 0;
- ``SparseMountainCar-v0`` (or any env id): the agent trains on the task as usual.

    .venv/bin/python bench/ge_width_diagnostics.py zero-targets --updates 20000
    .venv/bin/python bench/ge_width_diagnostics.py SparseMountainCar-v0 --updates 15000 \\
        --set prior_scale=1.0
"""

from __future__ import annotations

import argparse
import json

import gymnasium as gym
import numpy as np
import torch
from torch.nn import functional as F

import ge_envs
from ge_agents import make_agent
from ge_agents.cli import parse_assignments


def entropy_gradient(agent, rho: torch.Tensor, loc: torch.Tensor, scale: float) -> torch.Tensor:
    """d(-scale * neg_kl)/d rho in closed form, for rho of shape (S, R)."""
    sigma = F.softplus(rho)
    dsigma = torch.sigmoid(rho)
    grad = -1.0 / sigma  # d(-H)/d sigma
    precision = agent.online.prior_precision
    if precision is not None:
        grad = grad + sigma * precision  # d(E_q[-log p])/d sigma
    return scale * grad * dsigma


def layer_slices(agent) -> list[slice]:
    """The columns of each layer's rho entries (weight and bias) within the scale block."""
    slices, start = [], 0
    sizes = agent.online.scale_sizes
    for i in range(0, len(sizes), 2):
        slices.append(slice(start, start + sizes[i] + sizes[i + 1]))
        start += sizes[i] + sizes[i + 1]
    return slices


def dead_fraction(agent, obs: torch.Tensor) -> list[float]:
    """Per hidden layer, the share of units that no row of ``obs`` activates under the mean."""
    from ge_agents.posteriors import Noise

    with torch.no_grad():
        locs, scales = agent.online.params()[:2]
        x, dead = obs[None], []
        for i, layer in enumerate(agent.online.layers[:-1]):
            x = torch.relu(layer(locs[i], scales[i], x, Noise.MEAN, None))
            dead.append(float((x.amax(dim=1) <= 0).float().mean()))
    return dead


class ZeroTargets:
    """Feeds the agent 4-dim N(0, 1) observations with reward 0 and ``terminated=True``."""

    def __init__(self, seed: int):
        self.rng = np.random.default_rng(seed)
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, (4,), np.float32)
        self.action_space = gym.spaces.Discrete(2)

    def fill(self, agent, count: int) -> None:
        """Store ``count`` transitions whose target is 0."""
        for _ in range(count):
            obs = self.rng.standard_normal(4).astype(np.float32)
            agent.observe(obs, int(self.rng.integers(2)), 0.0, obs, True, False)

    def sample_obs(self, count: int) -> torch.Tensor:
        """Fresh inputs (count, 4), to probe which units are dead."""
        return torch.from_numpy(self.rng.standard_normal((count, 4)).astype(np.float32))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("problem", help="zero-targets, or a Gymnasium env id")
    parser.add_argument("--updates", type=int, default=20_000)
    parser.add_argument("--every", type=int, default=2_500)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--set", nargs="*", default=[], help="config overrides, key=value")
    parser.add_argument("--json", help="also write the rows to this JSON file")
    args = parser.parse_args()
    torch.set_num_threads(1)
    torch.set_flush_denormal(True)
    gym.register_envs(ge_envs)
    config = parse_assignments(args.set, "--set")
    zero = args.problem == "zero-targets"
    env = ZeroTargets(args.seed) if zero else gym.make(args.problem)
    agent = make_agent("ge", env.observation_space, env.action_space, config, seed=args.seed)
    L, R = sum(agent.online.loc_sizes), sum(agent.online.scale_sizes)
    slices = layer_slices(agent)
    if zero:
        env.fill(agent, 2_000)
        probe = env.sample_obs(512)
    else:
        obs, _ = env.reset(seed=args.seed)
        seen = []
    sums = {k: np.zeros(len(slices)) for k in ("data", "data_sq", "ent", "ent_sq", "step")}
    rows, count = [], 0
    while agent.updates < args.updates:
        if not zero:
            action = agent.act(obs)
            next_obs, reward, terminated, truncated, _ = env.step(action)
            agent.observe(obs, action, reward, next_obs, terminated, truncated)
            seen.append(obs)
            obs = env.reset()[0] if terminated or truncated else next_obs
        rho_before = agent.online.phi.detach()[0, L : L + R].clone()
        loc_before = agent.online.phi.detach()[0, :L].clone()
        scale = agent.config.entropy_scale
        scale = 1.0 / len(agent.buffer) if scale is None else scale
        updates = agent.updates
        agent.update()
        if agent.updates == updates:
            continue
        grad = agent.online.phi.grad[0, L : L + R]
        ent = entropy_gradient(agent, rho_before[None], loc_before[None], scale)[0]
        data = grad - ent
        step = agent.online.phi.detach()[0, L : L + R] - rho_before
        for k, part in enumerate(slices):
            sums["data"][k] += float(data[part].mean())
            sums["data_sq"][k] += float(data[part].square().mean())
            sums["ent"][k] += float(ent[part].mean())
            sums["ent_sq"][k] += float(ent[part].square().mean())
            sums["step"][k] += float(step[part].mean())
        count += 1
        if agent.updates % args.every == 0:
            if not zero:
                probe = torch.from_numpy(np.stack(seen[-512:]).astype(np.float32))
            sigma = F.softplus(agent.online.phi.detach()[0, L : L + R])
            dead = dead_fraction(agent, probe) + [0.0]
            for k, part in enumerate(slices):
                row = {
                    "update": agent.updates,
                    "layer": k,
                    "sigma_mean": float(sigma[part].mean()),
                    "sigma_max": float(sigma[part].max()),
                    "data_grad_mean": sums["data"][k] / count,
                    "data_grad_rms": float(np.sqrt(sums["data_sq"][k] / count)),
                    "entropy_grad_mean": sums["ent"][k] / count,
                    "entropy_grad_rms": float(np.sqrt(sums["ent_sq"][k] / count)),
                    "rho_step_mean": sums["step"][k] / count,
                    "dead_units": dead[k],
                }
                rows.append(row)
                print(
                    f"{row['update']:6d} layer {k}: sigma mean {row['sigma_mean']:.3f} "
                    f"max {row['sigma_max']:.2f} | data grad mean {row['data_grad_mean']:+.1e} "
                    f"rms {row['data_grad_rms']:.1e} | "
                    f"entropy grad {row['entropy_grad_mean']:+.1e} | "
                    f"rho step {row['rho_step_mean']:+.1e} | dead {row['dead_units']:.0%}",
                    flush=True,
                )
            sums = {k: np.zeros(len(slices)) for k in sums}
            count = 0
    if args.json:
        with open(args.json, "w") as f:
            json.dump({"problem": args.problem, "config": config, "rows": rows}, f, indent=1)


if __name__ == "__main__":
    main()
