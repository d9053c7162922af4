"""The Q network: a ReLU MLP of posterior layers, batched over seeds, with K output heads."""

from __future__ import annotations

from collections.abc import Sequence

import torch
from torch import nn

from ge_agents.posteriors import Noise


class QNetwork(nn.Module):
    """Q_theta(s, .) for S seeds at once, with ``num_heads`` heads (K = 1 unless an ensemble).

    Maps observations of shape (S, B, obs_dim) to action values of shape (S, B, K, A). The torso
    and the head layer are built by ``layer`` (a class from ``ge_agents.posteriors``); an
    ensemble is a Dirac torso whose last layer is K heads side by side.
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
        self.num_heads, self.num_actions = num_heads, num_actions
        sizes = [obs_dim, *hidden_sizes, num_heads * num_actions]
        self.layers = nn.ModuleList(
            layer(n_in, n_out, generators, rho)
            for n_in, n_out in zip(sizes, sizes[1:], strict=False)
        )

    def forward(self, obs: torch.Tensor, noise: Noise, generators) -> torch.Tensor:
        """Return action values of shape (S, B, K, A) under ``noise``."""
        x = obs
        for i, layer in enumerate(self.layers):
            x = layer(x, noise, generators)
            if i < len(self.layers) - 1:
                x = torch.relu(x)
        return x.unflatten(-1, (self.num_heads, self.num_actions))

    def resample(self, seeds: torch.Tensor, generators) -> None:
        """Draw a new held theta for the seeds whose index is in ``seeds``."""
        for layer in self.layers:
            layer.resample(seeds, generators)

    def entropy(self) -> torch.Tensor:
        """H(q_phi) per seed, shape (S,)."""
        return sum(layer.entropy() for layer in self.layers)
