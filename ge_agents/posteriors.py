"""Parameter distributions q_phi(theta), as batched linear layers with a leading seed axis.

A layer maps inputs of shape (S, B, in) to (S, B, out), where S is the number of seeds trained in
lockstep. It owns no parameters: it declares its part of phi, location entries (``loc_shapes``)
and scale entries (``scale_shapes``, stored raw and mapped by ``scale_transform``), and reads
views of the network's flat phi (``ge_agents.networks``). A forward pass uses one of three
thetas (``Noise``):

- ``MEAN``: theta = the mean of q (greedy evaluation, ``explore=False``).
- ``SAMPLE``: a fresh theta ~ q, from standard normals ``eps`` of shape ``noise_shape(B)``
  that the network draws for all layers at once. The independent Gaussian draws one theta per
  minibatch element through the local reparameterization trick (Kingma et al. 2015): given the
  input x, each output is Gaussian with mean x mu and variance x^2 sigma^2, so sampling the
  outputs samples theta exactly and costs out, not in x out, normals. Factorized noise draws one
  theta per seed per call, as Fortunato et al. (2018) do.
- ``HELD``: the theta last drawn by ``resample`` (acting with theta held for an episode).
"""

from __future__ import annotations

import enum
import math
from collections.abc import Callable, Sequence

import torch
from torch import nn
from torch.nn import functional as F

FACTORIZED_SIGMA0 = 0.5  # Fortunato et al. (2018), Section 3.1
LOG_2PI_E = math.log(2 * math.pi * math.e)
Params = dict[str, torch.Tensor]
Shapes = dict[str, tuple[int, ...]]


class Noise(enum.Enum):
    """Which theta a forward pass uses."""

    MEAN = "mean"
    SAMPLE = "sample"
    HELD = "held"


def per_seed_normal(generators: Sequence[torch.Generator], shape: tuple[int, ...]) -> torch.Tensor:
    """Draw standard normals of shape (S, *shape), slice s from ``generators[s]``."""
    return torch.stack([torch.randn(shape, generator=g) for g in generators])


def _uniform(shape: tuple[int, ...], fan_in: int, generator: torch.Generator) -> torch.Tensor:
    """PyTorch's default Linear init, U(-1/sqrt(fan_in), 1/sqrt(fan_in))."""
    bound = 1.0 / math.sqrt(fan_in)
    return torch.empty(shape).uniform_(-bound, bound, generator=generator)


class DiracLinear(nn.Module):
    """q(theta) = delta(theta - phi): a plain linear layer (DQN, Bootstrapped DQN)."""

    scale_transform: Callable[[torch.Tensor], torch.Tensor] | None = None

    def __init__(self, in_features: int, out_features: int, num_seeds: int, rho: float = 0.0):
        super().__init__()
        self.in_features, self.out_features = in_features, out_features

    def loc_shapes(self) -> Shapes:
        """Per-seed shapes of this layer's location entries of phi."""
        return {"weight": (self.in_features, self.out_features), "bias": (1, self.out_features)}

    def scale_shapes(self) -> Shapes:
        """Per-seed shapes of this layer's scale entries of phi (none for a Dirac)."""
        return {}

    def initial(self, name: str, generator: torch.Generator) -> torch.Tensor:
        """PyTorch's default initial value of one seed's location entry ``name``."""
        return _uniform(self.loc_shapes()[name], self.in_features, generator)

    def noise_shape(self, batch: int) -> tuple[int, ...]:
        """Per-seed shape of the normals a ``SAMPLE`` pass needs (none for a Dirac)."""
        return (0,)

    def forward(
        self, loc: Params, scale: Params, x: torch.Tensor, noise: Noise, eps
    ) -> torch.Tensor:
        """Return x W + b for inputs of shape (S, B, in)."""
        return torch.baddbmm(loc["bias"], x, loc["weight"])

    def resample(self, seeds: torch.Tensor, generators) -> None:
        """Nothing to draw: theta = phi."""

    @staticmethod
    def entropy(scales: torch.Tensor) -> torch.Tensor:
        """Zero per seed: no entropy term in the loss (shape (S,))."""
        return scales.new_zeros(scales.shape[0])


class GaussianLinear(DiracLinear):
    """Independent Gaussian per weight, N(mu, softplus(rho)^2) (GE; NoisyNet ``independent``)."""

    scale_transform = staticmethod(F.softplus)

    def __init__(self, in_features: int, out_features: int, num_seeds: int, rho: float):
        super().__init__(in_features, out_features, num_seeds)
        self.rho = float(rho)
        self.register_buffer("weight_eps", torch.zeros(num_seeds, in_features, out_features))
        self.register_buffer("bias_eps", torch.zeros(num_seeds, 1, out_features))

    def loc_shapes(self) -> Shapes:
        """A mean for each weight and bias."""
        return {
            "weight_mu": (self.in_features, self.out_features),
            "bias_mu": (1, self.out_features),
        }

    def scale_shapes(self) -> Shapes:
        """A rho for each weight and bias; the layer reads sigma = softplus(rho)."""
        return {
            "weight_sigma": (self.in_features, self.out_features),
            "bias_sigma": (1, self.out_features),
        }

    def initial(self, name: str, generator: torch.Generator) -> torch.Tensor:
        """Means as PyTorch's default init; every rho at the configured ``rho``."""
        if name.endswith("_sigma"):
            return torch.full(self.scale_shapes()[name], self.rho)
        return _uniform(self.loc_shapes()[name], self.in_features, generator)

    def noise_shape(self, batch: int) -> tuple[int, ...]:
        """One normal per output per minibatch element (local reparameterization)."""
        return (batch, self.out_features)

    def forward(
        self, loc: Params, scale: Params, x: torch.Tensor, noise: Noise, eps
    ) -> torch.Tensor:
        """Return the layer's outputs under ``noise`` for inputs of shape (S, B, in)."""
        mean = torch.baddbmm(loc["bias_mu"], x, loc["weight_mu"])
        if noise is Noise.MEAN:
            return mean
        weight_sigma, bias_sigma = scale["weight_sigma"], scale["bias_sigma"]
        if noise is Noise.HELD:
            return mean + torch.baddbmm(
                bias_sigma * self.bias_eps, x, weight_sigma * self.weight_eps
            )
        variance = torch.baddbmm(bias_sigma.square(), x.square(), weight_sigma.square())
        return mean + variance.sqrt() * eps

    @torch.no_grad()
    def resample(self, seeds: torch.Tensor, generators) -> None:
        """Draw a new held theta for the seeds whose index is in ``seeds``."""
        for s in seeds.tolist():
            self.weight_eps[s] = torch.randn(self.weight_eps.shape[1:], generator=generators[s])
            self.bias_eps[s] = torch.randn(self.bias_eps.shape[1:], generator=generators[s])

    @staticmethod
    def entropy(scales: torch.Tensor) -> torch.Tensor:
        """H(q) per seed from all its sigmas (S, R): sum of log(sigma) + R log(2 pi e) / 2."""
        return scales.log().sum(dim=1) + 0.5 * LOG_2PI_E * scales.shape[1]


def _signed_sqrt(x: torch.Tensor) -> torch.Tensor:
    """Fortunato's f(x) = sgn(x) sqrt(|x|)."""
    return x.sign() * x.abs().sqrt()


class FactorizedLinear(DiracLinear):
    """Fortunato et al.'s factorized Gaussian noise: eps_ij = f(eps_i) f(eps_j) (NoisyNet).

    The stds are learned directly (no softplus) and start at sigma_0 / sqrt(in), sigma_0 = 0.5,
    as in the NoisyNet paper; ``rho`` is not used.
    """

    def __init__(self, in_features: int, out_features: int, num_seeds: int, rho: float = 0.0):
        super().__init__(in_features, out_features, num_seeds)
        self.register_buffer("held_eps", torch.zeros(num_seeds, 1, in_features + out_features))

    loc_shapes = GaussianLinear.loc_shapes
    scale_shapes = GaussianLinear.scale_shapes

    def initial(self, name: str, generator: torch.Generator) -> torch.Tensor:
        """Means as PyTorch's default init; stds sigma_0 / sqrt(in)."""
        if name.endswith("_sigma"):
            value = FACTORIZED_SIGMA0 / math.sqrt(self.in_features)
            return torch.full(self.scale_shapes()[name], value)
        return _uniform(self.loc_shapes()[name], self.in_features, generator)

    def noise_shape(self, batch: int) -> tuple[int, ...]:
        """One noise vector per seed for the whole minibatch: eps_in and eps_out side by side."""
        return (1, self.in_features + self.out_features)

    def forward(
        self, loc: Params, scale: Params, x: torch.Tensor, noise: Noise, eps
    ) -> torch.Tensor:
        """Return x (mu + sigma * f_in f_out^T) + b, computed without forming the noise matrix."""
        mean = torch.baddbmm(loc["bias_mu"], x, loc["weight_mu"])
        if noise is Noise.MEAN:
            return mean
        f = _signed_sqrt(self.held_eps if noise is Noise.HELD else eps)
        f_in, f_out = f[..., : self.in_features], f[..., self.in_features :]
        return mean + torch.baddbmm(scale["bias_sigma"], x * f_in, scale["weight_sigma"]) * f_out

    @torch.no_grad()
    def resample(self, seeds: torch.Tensor, generators) -> None:
        """Draw new held noise for the seeds whose index is in ``seeds``."""
        for s in seeds.tolist():
            self.held_eps[s] = torch.randn(self.held_eps.shape[1:], generator=generators[s])
