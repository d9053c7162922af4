"""Parameter distributions q_phi(theta), as batched linear layers with a leading seed axis.

Every layer maps inputs of shape (S, B, in) to (S, B, out), where S is the number of seeds
trained in lockstep; its parameters carry the same leading S axis, so seed s only ever reads
slice s. A layer is asked for one of three kinds of forward pass (``Noise``):

- ``MEAN``: theta = the mean of q (greedy evaluation, ``explore=False``).
- ``SAMPLE``: a fresh theta ~ q. The independent Gaussian draws one per minibatch element through
  the local reparameterization trick (Kingma et al. 2015): given the input x, each output is
  Gaussian with mean x mu and variance x^2 sigma^2, so sampling the outputs samples theta exactly
  and costs out, not in x out, normals. Factorized noise draws one theta per seed per call, as
  Fortunato et al. (2018) do.
- ``HELD``: the theta last drawn by ``resample`` (acting with theta held for an episode).

Noise comes from one ``torch.Generator`` per seed, so a seed's draws do not depend on its batch.
"""

from __future__ import annotations

import enum
import math
from collections.abc import Sequence

import torch
from torch import nn
from torch.nn import functional as F

FACTORIZED_SIGMA0 = 0.5  # Fortunato et al. (2018), Section 3.1
LOG_2PI_E = math.log(2 * math.pi * math.e)


class Noise(enum.Enum):
    """Which theta a forward pass uses."""

    MEAN = "mean"
    SAMPLE = "sample"
    HELD = "held"


def per_seed_normal(generators: Sequence[torch.Generator], shape: tuple[int, ...]) -> torch.Tensor:
    """Draw standard normals of shape (S, *shape), slice s from ``generators[s]``."""
    return torch.stack([torch.randn(shape, generator=g) for g in generators])


def _uniform_init(num_seeds: int, shape: tuple[int, ...], fan_in: int, generators) -> torch.Tensor:
    """PyTorch's default Linear init, U(-1/sqrt(fan_in), 1/sqrt(fan_in)), seed by seed."""
    bound = 1.0 / math.sqrt(fan_in)
    slices = [torch.empty(shape).uniform_(-bound, bound, generator=g) for g in generators]
    return torch.stack(slices) if slices else torch.empty(num_seeds, *shape)


class DiracLinear(nn.Module):
    """q(theta) = delta(theta - phi): a plain linear layer (DQN, Bootstrapped DQN)."""

    def __init__(self, in_features: int, out_features: int, generators, rho: float = 0.0):
        super().__init__()
        S = len(generators)
        self.weight = nn.Parameter(
            _uniform_init(S, (in_features, out_features), in_features, generators)
        )
        self.bias = nn.Parameter(_uniform_init(S, (1, out_features), in_features, generators))

    def forward(self, x: torch.Tensor, noise: Noise, generators) -> torch.Tensor:
        """Return x W + b for inputs of shape (S, B, in)."""
        return torch.baddbmm(self.bias, x, self.weight)

    def resample(self, seeds: torch.Tensor, generators) -> None:
        """Nothing to draw: theta = phi."""

    def entropy(self) -> torch.Tensor:
        """Zero per seed: a Dirac delta has no differential entropy to reward (shape (S,))."""
        return self.weight.new_zeros(self.weight.shape[0])


class GaussianLinear(nn.Module):
    """Independent Gaussian per weight, N(mu, softplus(rho)^2) (GE; NoisyNet ``independent``)."""

    def __init__(self, in_features: int, out_features: int, generators, rho: float):
        super().__init__()
        S = len(generators)
        self.weight_mu = nn.Parameter(
            _uniform_init(S, (in_features, out_features), in_features, generators)
        )
        self.bias_mu = nn.Parameter(_uniform_init(S, (1, out_features), in_features, generators))
        self.weight_rho = nn.Parameter(torch.full((S, in_features, out_features), float(rho)))
        self.bias_rho = nn.Parameter(torch.full((S, 1, out_features), float(rho)))
        self.register_buffer("weight_eps", torch.zeros(S, in_features, out_features))
        self.register_buffer("bias_eps", torch.zeros(S, 1, out_features))

    def forward(self, x: torch.Tensor, noise: Noise, generators) -> torch.Tensor:
        """Return the layer's outputs under ``noise`` for inputs of shape (S, B, in)."""
        mean = torch.baddbmm(self.bias_mu, x, self.weight_mu)
        if noise is Noise.MEAN:
            return mean
        weight_sigma, bias_sigma = F.softplus(self.weight_rho), F.softplus(self.bias_rho)
        if noise is Noise.HELD:
            return mean + torch.baddbmm(
                bias_sigma * self.bias_eps, x, weight_sigma * self.weight_eps
            )
        variance = torch.baddbmm(bias_sigma.square(), x.square(), weight_sigma.square())
        return mean + variance.sqrt() * per_seed_normal(generators, tuple(mean.shape[1:]))

    @torch.no_grad()
    def resample(self, seeds: torch.Tensor, generators) -> None:
        """Draw a new held theta for the seeds whose index is in ``seeds``."""
        for s in seeds.tolist():
            self.weight_eps[s] = torch.randn(self.weight_eps.shape[1:], generator=generators[s])
            self.bias_eps[s] = torch.randn(self.bias_eps.shape[1:], generator=generators[s])

    def entropy(self) -> torch.Tensor:
        """H(q) per seed, sum over weights of log(sigma) + log(2 pi e) / 2 (shape (S,))."""
        log_sigma = [F.softplus(rho).log().flatten(1) for rho in (self.weight_rho, self.bias_rho)]
        log_sigma = torch.cat(log_sigma, dim=1)
        return log_sigma.sum(dim=1) + 0.5 * LOG_2PI_E * log_sigma.shape[1]


def _signed_sqrt(x: torch.Tensor) -> torch.Tensor:
    """Fortunato's f(x) = sgn(x) sqrt(|x|)."""
    return x.sign() * x.abs().sqrt()


class FactorizedLinear(nn.Module):
    """Fortunato et al.'s factorized Gaussian noise: eps_ij = f(eps_i) f(eps_j) (NoisyNet).

    The std parameters are learned directly and start at sigma_0 / sqrt(in), sigma_0 = 0.5, as in
    the NoisyNet paper; ``rho`` is not used.
    """

    def __init__(self, in_features: int, out_features: int, generators, rho: float = 0.0):
        super().__init__()
        S = len(generators)
        bound = 1.0 / math.sqrt(in_features)
        self.weight_mu = nn.Parameter(
            _uniform_init(S, (in_features, out_features), in_features, generators)
        )
        self.bias_mu = nn.Parameter(_uniform_init(S, (1, out_features), in_features, generators))
        self.weight_sigma = nn.Parameter(
            torch.full((S, in_features, out_features), FACTORIZED_SIGMA0 * bound)
        )
        self.bias_sigma = nn.Parameter(torch.full((S, 1, out_features), FACTORIZED_SIGMA0 * bound))
        self.register_buffer("in_eps", torch.zeros(S, 1, in_features))
        self.register_buffer("out_eps", torch.zeros(S, 1, out_features))

    def _draw(self, generators) -> tuple[torch.Tensor, torch.Tensor]:
        """One factorized noise per seed: f(eps_in) of shape (S, 1, in), f(eps_out) (S, 1, out)."""
        in_eps = per_seed_normal(generators, tuple(self.in_eps.shape[1:]))
        out_eps = per_seed_normal(generators, tuple(self.out_eps.shape[1:]))
        return _signed_sqrt(in_eps), _signed_sqrt(out_eps)

    def forward(self, x: torch.Tensor, noise: Noise, generators) -> torch.Tensor:
        """Return x (mu + sigma * f_in f_out^T) + b, computed without forming the noise matrix."""
        mean = torch.baddbmm(self.bias_mu, x, self.weight_mu)
        if noise is Noise.MEAN:
            return mean
        in_eps, out_eps = (
            (self.in_eps, self.out_eps) if noise is Noise.HELD else self._draw(generators)
        )
        return mean + torch.baddbmm(self.bias_sigma, x * in_eps, self.weight_sigma) * out_eps

    @torch.no_grad()
    def resample(self, seeds: torch.Tensor, generators) -> None:
        """Draw new held noise for the seeds whose index is in ``seeds``."""
        for s in seeds.tolist():
            in_eps, out_eps = self._draw([generators[s]])
            self.in_eps[s], self.out_eps[s] = in_eps[0], out_eps[0]

    def entropy(self) -> torch.Tensor:
        """Zero per seed: NoisyNet's loss has no entropy term (shape (S,))."""
        return self.weight_mu.new_zeros(self.weight_mu.shape[0])
