"""The Q network: a ReLU MLP of posterior layers, batched over seeds, with K output heads.

All of phi lives in one parameter of shape (S, P): row s is seed s's phi, as in the paper's
notation, and the layers read views of it. One tensor makes the optimizer step one fused kernel
and the target copy one copy. It also keeps the seeds apart bit for bit: elementwise kernels run
SIMD code on whole blocks and scalar code on a tensor's tail, which round differently (Adam's
fused kernel, exp and log), so each row is padded to a multiple of ``ROW_ALIGNMENT`` entries and
a seed's entries sit at the same block positions whatever its place in the batch.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import torch
from torch import nn

from ge_agents.posteriors import Noise, Params

ROW_ALIGNMENT = 64


class QNetwork(nn.Module):
    """Q_theta(s, .) for S seeds at once, with ``num_heads`` heads (K = 1 unless an ensemble).

    Maps observations of shape (S, B, obs_dim) to action values of shape (S, B, K, A). Every layer
    is built by ``layer`` (a class from ``ge_agents.posteriors``); an ensemble is a Dirac torso
    whose last layer is K heads side by side.
    """

    def __init__(
        self,
        layer: type[nn.Module],
        obs_dim: int,
        num_actions: int,
        hidden_sizes: Sequence[int],
        generators: Sequence[torch.Generator],
        rho: float,
        num_heads: int = 1,
    ):
        super().__init__()
        self.num_heads, self.num_actions, S = num_heads, num_actions, len(generators)
        sizes = [obs_dim, *hidden_sizes, num_heads * num_actions]
        self.layers = nn.ModuleList(
            layer(n_in, n_out, S, rho) for n_in, n_out in zip(sizes, sizes[1:], strict=False)
        )
        self.layout: list[dict[str, tuple[int, tuple[int, ...]]]] = []
        offset = 0
        for each in self.layers:
            entries = {}
            for name, shape in each.shapes().items():
                entries[name] = (offset, shape)
                offset += math.prod(shape)
            self.layout.append(entries)
        width = -(-offset // ROW_ALIGNMENT) * ROW_ALIGNMENT
        rows = [self._initial_row(g, width) for g in generators]
        self.phi = nn.Parameter(torch.stack(rows) if rows else torch.zeros(0, width))

    def _initial_row(self, generator: torch.Generator, width: int) -> torch.Tensor:
        """One seed's initial phi, drawn layer by layer from its generator, zero-padded."""
        row = torch.zeros(width)
        for each, entries in zip(self.layers, self.layout, strict=True):
            for name, (start, shape) in entries.items():
                row[start : start + math.prod(shape)] = each.initial(name, generator).flatten()
        return row

    def params(self, index: int) -> Params:
        """Views of phi for layer ``index``, each of shape (S, *per-seed shape)."""
        S = self.phi.shape[0]
        return {
            name: self.phi[:, start : start + math.prod(shape)].view(S, *shape)
            for name, (start, shape) in self.layout[index].items()
        }

    def forward(self, obs: torch.Tensor, noise: Noise, generators) -> torch.Tensor:
        """Return action values of shape (S, B, K, A) under ``noise``."""
        x = obs
        for i, layer in enumerate(self.layers):
            x = layer(self.params(i), x, noise, generators)
            if i < len(self.layers) - 1:
                x = torch.relu(x)
        return x.unflatten(-1, (self.num_heads, self.num_actions))

    def resample(self, seeds: torch.Tensor, generators) -> None:
        """Draw a new held theta for the seeds whose index is in ``seeds``."""
        for layer in self.layers:
            layer.resample(seeds, generators)

    def entropy(self) -> torch.Tensor:
        """H(q_phi) per seed, shape (S,)."""
        return sum(layer.entropy(self.params(i)) for i, layer in enumerate(self.layers))
