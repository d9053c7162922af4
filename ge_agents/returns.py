"""Return distributions Z_theta(s, a) and the losses they imply, as pure tensor functions.

Shapes: ``q`` and ``target`` are (S, B, K) (seeds, minibatch, heads); ``mask`` is (S, B, K) with
1 where head k trains on transition b; losses are per seed, shape (S,). Each return model also
gives its loss's gradient by hand, d loss / dq and d loss / d neg_kl, for the training step.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import torch

from ge_agents.posteriors import per_seed_normal


def squared_td_loss(q: torch.Tensor, target: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """Mean over minibatch and heads of (Q - x)^2, where ``mask`` is 1 (DQN's loss)."""
    return ((q - target).square() * mask).sum(dim=(1, 2)) / mask.sum(dim=(1, 2)).clamp(min=1)


def squared_td_loss_and_gradient(
    q: torch.Tensor, target: torch.Tensor, mask: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor]:
    """``squared_td_loss`` (the same bits) and its gradient in q, from one Q - x.

    The gradient is 2 (Q - x) mask / mask count; shapes (S,) and (S, B, K).
    """
    count = mask.sum(dim=(1, 2), keepdim=True).clamp_(min=1)
    masked = (q - target).mul_(mask)  # a 0/1 mask: (Q - x)^2 mask = ((Q - x) mask) (Q - x) mask
    loss = masked.square().sum(dim=(1, 2)).div_(count.view(-1))
    return loss, masked.mul_(2 / count)


def gaussian_nll_loss(
    q: torch.Tensor, target: torch.Tensor, mask: torch.Tensor, sigma: float
) -> torch.Tensor:
    """Mean of (Q - x)^2 / (2 sigma^2): the NLL of x under N(Q, sigma^2), up to a constant."""
    return squared_td_loss(q, target, mask) / (2 * sigma**2)


def ge_loss(
    q: torch.Tensor,
    target: torch.Tensor,
    mask: torch.Tensor,
    sigma: float,
    neg_kl: torch.Tensor,
    entropy_scale: float,
) -> torch.Tensor:
    """GE's loss, the minibatch estimate of eq. (7) divided by |B|.

    ``mean_j (Q_theta_j(s_j, a_j) - x_j)^2 / (2 sigma^2) - entropy_scale * neg_kl``, with the
    theta_j already drawn into ``q``. ``neg_kl`` (S,) is -KL(q_phi || p) up to a constant: the
    entropy H(q_phi) under the paper's flat prior. ``entropy_scale`` is 1 / |B| by default
    (``LearnerConfig.entropy_scale`` overrides it).
    """
    return gaussian_nll_loss(q, target, mask, sigma) - entropy_scale * neg_kl


@dataclass(frozen=True)
class PointReturn:
    """Z(s, a) = delta(Q(s, a)): the squared TD error, targets without noise."""

    regularized = False
    """Whether the loss has the -KL(q || p) term (so the network computes it)."""
    noisy = False
    """Whether targets are x = r + gamma (Q(s', a') + sigma eps): not for a point return."""

    def loss(self, q, target, mask, neg_kl, entropy_scale) -> torch.Tensor:
        """Squared TD error per seed; a point return ignores the KL term."""
        return squared_td_loss(q, target, mask)

    def loss_and_gradient(self, q, target, mask, neg_kl, entropy_scale) -> tuple:
        """(``loss``, d loss / dq, d loss / d neg_kl: None, no KL term), sharing their work."""
        loss, dq = squared_td_loss_and_gradient(q, target, mask)
        return loss, dq, None

    def target_noise(self, shape, generators) -> torch.Tensor | float:
        """No noise: x = r + gamma Q(s', a')."""
        return 0.0


@dataclass(frozen=True)
class GaussianReturn:
    """Z(s, a) = N(Q(s, a), sigma^2) with fixed sigma (Section 4.3).

    ``sigma`` is one value for every seed, or a tuple of one per seed (grid points of a sweep
    sharing a lockstep batch); the arithmetic is per seed either way, so a seed's bits do not
    depend on its batch-mates'. ``entropy_scale`` is a tensor of one weight per seed, or one.
    """

    sigma: float | tuple[float, ...]
    noisy_targets: bool = True
    regularized = True

    @property
    def noisy(self) -> bool:
        """Whether targets are x = r + gamma (Q(s', a') + sigma eps) (Algorithm 2, line 10)."""
        return self.noisy_targets

    @functools.cached_property
    def sigmas(self) -> torch.Tensor:
        """The std sigma per seed (or one for all), shape (S, 1, 1) or (1, 1, 1)."""
        values = self.sigma if isinstance(self.sigma, tuple) else (self.sigma,)
        return torch.tensor(values, dtype=torch.float32).view(-1, 1, 1)

    @functools.cached_property
    def _two_variances(self) -> torch.Tensor:
        """2 sigma^2 per seed, shape (S,) or (1,), rounded once from the exact value."""
        values = self.sigma if isinstance(self.sigma, tuple) else (self.sigma,)
        return torch.tensor([2 * s**2 for s in values], dtype=torch.float32)

    def loss(self, q, target, mask, neg_kl, entropy_scale) -> torch.Tensor:
        """GE's loss per seed (``ge_loss``)."""
        return squared_td_loss(q, target, mask) / self._two_variances - entropy_scale * neg_kl

    def loss_and_gradient(self, q, target, mask, neg_kl, entropy_scale) -> tuple:
        """(``loss``, d loss / dq, d loss / d neg_kl), sharing their work."""
        squared, dq = squared_td_loss_and_gradient(q, target, mask)
        loss = squared / self._two_variances - entropy_scale * neg_kl  # as ``loss`` rounds
        return loss, dq.div_(self._two_variances.view(-1, 1, 1)), -entropy_scale

    def target_noise(self, shape, generators) -> torch.Tensor | float:
        """Return sigma * eps, eps ~ N(0, 1) per seed from its generator: a sample of Z(s', a')."""
        if not self.noisy:
            return 0.0
        return self.sigmas.view(-1, *([1] * len(shape))) * per_seed_normal(generators, shape)
