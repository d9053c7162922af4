"""The Q network: a ReLU MLP of posterior layers, batched over seeds, with K output heads.

All of phi lives in one parameter of shape (S, P): row s is seed s's phi, as in the paper's
notation, laid out as every layer's location entries, then every layer's scale entries, then
zero padding. The layers read views of it. This shape is what makes the network fast and exact:

- the optimizer step is one fused kernel, the target copy one copy, and one ``softplus`` maps
  all the rhos of a forward pass to sigmas, which the entropy H(q) and the prior term reuse;
- one ``split`` per pass (not a slice per entry) keeps the backward pass to a few concatenations;
- seeds stay apart bit for bit: elementwise kernels run SIMD code on whole blocks and scalar code
  on a tensor's tail, which round differently (Adam's fused kernel, exp, log), so each row is
  padded to a multiple of ``ROW_ALIGNMENT`` entries and a seed's entries sit at the same block
  positions whatever its place in the batch (with one torch thread, as the package runs).

The fresh normals of a ``SAMPLE`` pass are drawn for all layers in one call per seed.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import torch
from torch import nn

from ge_agents.posteriors import Noise, Params, per_seed_normal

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
        prior_scale: float | None = None,
    ):
        super().__init__()
        self.num_heads, self.num_actions, S = num_heads, num_actions, len(generators)
        self.scale_transform = layer.scale_transform
        self.entropy_of = layer.entropy
        sizes = [obs_dim, *hidden_sizes, num_heads * num_actions]
        self.layers = nn.ModuleList(
            layer(n_in, n_out, S, rho) for n_in, n_out in zip(sizes, sizes[1:], strict=False)
        )
        self.locs = [
            (i, n, s) for i, m in enumerate(self.layers) for n, s in m.loc_shapes().items()
        ]
        self.scales = [
            (i, n, s) for i, m in enumerate(self.layers) for n, s in m.scale_shapes().items()
        ]
        self.loc_sizes = [math.prod(shape) for _, _, shape in self.locs]
        self.scale_sizes = [math.prod(shape) for _, _, shape in self.scales]
        used = sum(self.loc_sizes) + sum(self.scale_sizes)
        self.padding = -(-used // ROW_ALIGNMENT) * ROW_ALIGNMENT - used
        self.phi = nn.Parameter(torch.stack([self._initial_row(g) for g in generators]))
        self.prior_precision = None if prior_scale is None else self._prior_precision(prior_scale)

    def _prior_precision(self, prior_scale: float) -> torch.Tensor:
        """1 / s^2 for each weight's prior N(0, s^2), s = prior_scale / sqrt(fan_in), shape (R,).

        The scale of a weight's prior follows PyTorch's init, whose std is 1 / sqrt(3 fan_in):
        with ``prior_scale`` = 1 a layer's prior output scale does not depend on its width.
        """
        if [shape for _, _, shape in self.locs] != [shape for _, _, shape in self.scales]:
            raise ValueError("a Gaussian prior needs one scale per location (Gaussian layers)")
        fan_ins = [self.layers[i].in_features for i, _, _ in self.scales]
        return torch.cat(
            [
                torch.full((size,), fan_in / prior_scale**2)
                for size, fan_in in zip(self.scale_sizes, fan_ins, strict=True)
            ]
        )

    def _initial_row(self, generator: torch.Generator) -> torch.Tensor:
        """One seed's initial phi, drawn entry by entry from its generator, zero-padded."""
        values = [
            self.layers[i].initial(name, generator).flatten()
            for i, name, _ in self.locs + self.scales
        ]
        return torch.cat([*values, torch.zeros(self.padding)])

    def params(self) -> tuple[list[Params], list[Params], torch.Tensor, torch.Tensor]:
        """Views of phi: per layer locations and (transformed) scales; all scales, all locations.

        Returns ``(locs, scales, scale_block, loc_block)``; the blocks have shapes (S, R), (S, L).
        """
        S = self.phi.shape[0]
        loc, raw_scale, _ = self.phi.split(
            [sum(self.loc_sizes), sum(self.scale_sizes), self.padding], dim=1
        )
        scale = raw_scale if self.scale_transform is None else self.scale_transform(raw_scale)
        locs: list[Params] = [{} for _ in self.layers]
        scales: list[Params] = [{} for _ in self.layers]
        for views, entries, block, sizes in (
            (locs, self.locs, loc, self.loc_sizes),
            (scales, self.scales, scale, self.scale_sizes),
        ):
            for (i, name, shape), chunk in zip(entries, block.split(sizes, dim=1), strict=True):
                views[i][name] = chunk.view(S, *shape)
        return locs, scales, scale, loc

    def _draw(self, noise: Noise, batch: int, generators) -> list[torch.Tensor | None]:
        """Fresh normals for every layer of a ``SAMPLE`` pass, one draw per seed."""
        shapes = [layer.noise_shape(batch) for layer in self.layers]
        sizes = [math.prod(shape) for shape in shapes]
        if noise is not Noise.SAMPLE or sum(sizes) == 0:
            return [None] * len(self.layers)
        flat = per_seed_normal(generators, (sum(sizes),))
        S = flat.shape[0]
        return [
            chunk.view(S, *shape)
            for chunk, shape in zip(flat.split(sizes, dim=1), shapes, strict=True)
        ]

    def q(self, params, obs: torch.Tensor, noise: Noise, generators) -> torch.Tensor:
        """Action values (S, B, K, A) of ``obs`` under ``noise``, from given ``params()``."""
        locs, scales = params[:2]
        eps = self._draw(noise, obs.shape[1], generators)
        x = obs
        for i, layer in enumerate(self.layers):
            x = layer(locs[i], scales[i], x, noise, eps[i])
            if i < len(self.layers) - 1:
                x = torch.relu(x)
        return x.unflatten(-1, (self.num_heads, self.num_actions))

    def forward(self, obs: torch.Tensor, noise: Noise, generators) -> torch.Tensor:
        """Return action values of shape (S, B, K, A) under ``noise``."""
        return self.q(self.params(), obs, noise, generators)

    def evaluate(self, obs, noise: Noise, generators) -> tuple[torch.Tensor, torch.Tensor]:
        """Return action values (S, B, K, A) and ``neg_kl`` per seed (S,), sharing one pass."""
        params = self.params()
        return self.q(params, obs, noise, generators), self.neg_kl(params)

    def neg_kl(self, params) -> torch.Tensor:
        """-KL(q_phi || p) per seed (S,), up to a constant: H(q) + E_q[log p(theta)].

        With the flat prior (no ``prior_scale``) this is the entropy H(q) alone, as in eq. (7);
        with the Gaussian prior, E_q[log N(theta; 0, s^2)] = -sum (mu^2 + sigma^2) / (2 s^2)
        + const pulls every width towards its prior s, so the objective has a finite optimum.
        """
        _, _, scale, loc = params
        entropy = self.entropy_of(scale)
        if self.prior_precision is None:
            return entropy
        second_moment = loc.square() + scale.square()
        return entropy - 0.5 * (second_moment * self.prior_precision).sum(dim=1)

    def resample(self, seeds: torch.Tensor, generators) -> None:
        """Draw a new held theta for the seeds whose index is in ``seeds``."""
        for layer in self.layers:
            layer.resample(seeds, generators)
