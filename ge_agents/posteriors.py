"""Parameter distributions q_phi(theta), as batched linear layers with a leading seed axis.

A layer maps inputs of shape (S, B, in) to (S, B, out), where S is the number of seeds trained in
lockstep. It owns no parameters: it declares the shapes of its part of phi (``shapes``), draws
their initial values (``initial``), and reads them from a dict of views of the network's flat phi
(see ``ge_agents.networks``). A forward pass uses one of three thetas (``Noise``):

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
Params = dict[str, torch.Tensor]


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

    def __init__(self, in_features: int, out_features: int, num_seeds: int, rho: float = 0.0):
        super().__init__()
        self.in_features, self.out_features = in_features, out_features

    def shapes(self) -> dict[str, tuple[int, ...]]:
        """Per-seed shapes of this layer's part of phi."""
        return {"weight": (self.in_features, self.out_features), "bias": (1, self.out_features)}

    def initial(self, name: str, generator: torch.Generator) -> torch.Tensor:
        """PyTorch's default initial value of one seed's ``name``."""
        return _uniform(self.shapes()[name], self.in_features, generator)

    def forward(self, p: Params, x: torch.Tensor, noise: Noise, generators) -> torch.Tensor:
        """Return x W + b for inputs of shape (S, B, in)."""
        return torch.baddbmm(p["bias"], x, p["weight"])

    def resample(self, seeds: torch.Tensor, generators) -> None:
        """Nothing to draw: theta = phi."""

    def entropy(self, p: Params) -> torch.Tensor:
        """Zero per seed: a Dirac delta has no differential entropy to reward (shape (S,))."""
        return p["weight"].new_zeros(p["weight"].shape[0])


class GaussianLinear(DiracLinear):
    """Independent Gaussian per weight, N(mu, softplus(rho)^2) (GE; NoisyNet ``independent``)."""

    def __init__(self, in_features: int, out_features: int, num_seeds: int, rho: float):
        super().__init__(in_features, out_features, num_seeds)
        self.rho = float(rho)
        self.register_buffer("weight_eps", torch.zeros(num_seeds, in_features, out_features))
        self.register_buffer("bias_eps", torch.zeros(num_seeds, 1, out_features))

    def shapes(self) -> dict[str, tuple[int, ...]]:
        """Per-seed shapes: a mean and a rho for each weight and bias."""
        weight, bias = (self.in_features, self.out_features), (1, self.out_features)
        return {"weight_mu": weight, "bias_mu": bias, "weight_rho": weight, "bias_rho": bias}

    def initial(self, name: str, generator: torch.Generator) -> torch.Tensor:
        """Means as PyTorch's default init; every rho at the configured ``rho``."""
        if name.endswith("_rho"):
            return torch.full(self.shapes()[name], self.rho)
        return _uniform(self.shapes()[name], self.in_features, generator)

    def forward(self, p: Params, x: torch.Tensor, noise: Noise, generators) -> torch.Tensor:
        """Return the layer's outputs under ``noise`` for inputs of shape (S, B, in)."""
        mean = torch.baddbmm(p["bias_mu"], x, p["weight_mu"])
        if noise is Noise.MEAN:
            return mean
        weight_sigma, bias_sigma = F.softplus(p["weight_rho"]), F.softplus(p["bias_rho"])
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

    def entropy(self, p: Params) -> torch.Tensor:
        """H(q) per seed: the sum over weights of log(sigma) + log(2 pi e) / 2, shape (S,)."""
        log_sigmas = [F.softplus(p[name]).log().flatten(1) for name in ("weight_rho", "bias_rho")]
        count = sum(t.shape[1] for t in log_sigmas)
        return sum(t.sum(dim=1) for t in log_sigmas) + 0.5 * LOG_2PI_E * count


def _signed_sqrt(x: torch.Tensor) -> torch.Tensor:
    """Fortunato's f(x) = sgn(x) sqrt(|x|)."""
    return x.sign() * x.abs().sqrt()


class FactorizedLinear(DiracLinear):
    """Fortunato et al.'s factorized Gaussian noise: eps_ij = f(eps_i) f(eps_j) (NoisyNet).

    The stds are learned directly and start at sigma_0 / sqrt(in), sigma_0 = 0.5, as in the
    NoisyNet paper; ``rho`` is not used.
    """

    def __init__(self, in_features: int, out_features: int, num_seeds: int, rho: float = 0.0):
        super().__init__(in_features, out_features, num_seeds)
        self.register_buffer("in_eps", torch.zeros(num_seeds, 1, in_features))
        self.register_buffer("out_eps", torch.zeros(num_seeds, 1, out_features))

    def shapes(self) -> dict[str, tuple[int, ...]]:
        """Per-seed shapes: a mean and a std for each weight and bias."""
        weight, bias = (self.in_features, self.out_features), (1, self.out_features)
        return {"weight_mu": weight, "bias_mu": bias, "weight_sigma": weight, "bias_sigma": bias}

    def initial(self, name: str, generator: torch.Generator) -> torch.Tensor:
        """Means as PyTorch's default init; stds sigma_0 / sqrt(in)."""
        if name.endswith("_sigma"):
            return torch.full(self.shapes()[name], FACTORIZED_SIGMA0 / math.sqrt(self.in_features))
        return _uniform(self.shapes()[name], self.in_features, generator)

    def _draw(self, generators) -> tuple[torch.Tensor, torch.Tensor]:
        """One factorized noise per seed: f(eps_in) of shape (S, 1, in), f(eps_out) (S, 1, out)."""
        in_eps = per_seed_normal(generators, tuple(self.in_eps.shape[1:]))
        out_eps = per_seed_normal(generators, tuple(self.out_eps.shape[1:]))
        return _signed_sqrt(in_eps), _signed_sqrt(out_eps)

    def forward(self, p: Params, x: torch.Tensor, noise: Noise, generators) -> torch.Tensor:
        """Return x (mu + sigma * f_in f_out^T) + b, computed without forming the noise matrix."""
        mean = torch.baddbmm(p["bias_mu"], x, p["weight_mu"])
        if noise is Noise.MEAN:
            return mean
        held = noise is Noise.HELD
        in_eps, out_eps = (self.in_eps, self.out_eps) if held else self._draw(generators)
        return mean + torch.baddbmm(p["bias_sigma"], x * in_eps, p["weight_sigma"]) * out_eps

    @torch.no_grad()
    def resample(self, seeds: torch.Tensor, generators) -> None:
        """Draw new held noise for the seeds whose index is in ``seeds``."""
        for s in seeds.tolist():
            in_eps, out_eps = self._draw([generators[s]])
            self.in_eps[s], self.out_eps[s] = in_eps[0], out_eps[0]

    def entropy(self, p: Params) -> torch.Tensor:
        """Zero per seed: NoisyNet's loss has no entropy term (shape (S,))."""
        return p["weight_mu"].new_zeros(p["weight_mu"].shape[0])
