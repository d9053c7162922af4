"""Return distributions Z_theta(s, a) and the losses they imply, as pure tensor functions.

Shapes: ``q`` and ``target`` are (S, B, K) (seeds, minibatch, heads); ``mask`` is (S, B, K) with
1 where head k trains on transition b; losses are per seed, shape (S,). Each return model also
gives its loss's gradient by hand, d loss / dq and d loss / d neg_kl, for the training step.

A return model reads ``outputs_per_action`` network outputs per action (one value, or the M
logits of a categorical return, whose ``q`` and ``target`` then carry a last axis of M), turns
them into action values (``values``) and builds the TD target from the target network's outputs
at s' (``td_target``).
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import torch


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


def bootstrapped_target(reward, terminated, gamma: float, next_q) -> torch.Tensor:
    """The TD target r + gamma (1 - terminated) next_q, (S, B, K), from rewards and ends (S, B)."""
    bootstrap = gamma * (1.0 - terminated)[..., None]
    return torch.addcmul(reward[..., None], bootstrap, next_q)


@dataclass(frozen=True)
class PointReturn:
    """Z(s, a) = delta(Q(s, a)): the squared TD error, targets without noise."""

    regularized = False
    """Whether the loss has the -KL(q || p) term (so the network computes it)."""
    noisy = False
    """Whether targets are x = r + gamma (Q(s', a') + sigma eps): not for a point return."""
    outputs_per_action = 1

    def values(self, out: torch.Tensor) -> torch.Tensor:
        """Action values from the network's outputs: the outputs themselves."""
        return out

    def td_target(self, reward, terminated, gamma, next_out, noise) -> torch.Tensor:
        """The TD target r + gamma (1 - terminated) max_a' Q_theta-(s', a'), shape (S, B, K)."""
        return bootstrapped_target(reward, terminated, gamma, next_out.amax(dim=-1))

    def loss(self, q, target, mask, neg_kl, entropy_scale) -> torch.Tensor:
        """Squared TD error per seed; a point return ignores the KL term."""
        return squared_td_loss(q, target, mask)

    def loss_and_gradient(self, q, target, mask, neg_kl, entropy_scale) -> tuple:
        """(``loss``, d loss / dq, d loss / d neg_kl: None, no KL term), sharing their work."""
        loss, dq = squared_td_loss_and_gradient(q, target, mask)
        return loss, dq, None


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
    outputs_per_action = 1
    values = PointReturn.values

    def td_target(self, reward, terminated, gamma, next_out, noise) -> torch.Tensor:
        """The TD target r + gamma (1 - terminated) (max_a' Q_theta-(s', a') + sigma eps)."""
        next_q = next_out.amax(dim=-1)
        if noise is not None:
            next_q.addcmul_(noise, self.sigmas)
        return bootstrapped_target(reward, terminated, gamma, next_q)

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
        """GE's loss per seed, the minibatch estimate of eq. (7) divided by |B|.

        ``mean_j (Q_theta_j(s_j, a_j) - x_j)^2 / (2 sigma^2) - entropy_scale * neg_kl``, the
        theta_j already drawn into ``q``: the Gaussian NLL plus KL(q_phi || p) / |B| under the
        default Gaussian prior, minus H(q_phi) / |B| under the paper's flat prior. ``neg_kl``
        (S,) is -KL(q_phi || p) up to a constant (``QNetwork.neg_kl``); ``entropy_scale`` is
        1 / |B| by default (``LearnerConfig.entropy_scale`` overrides it).
        """
        return squared_td_loss(q, target, mask) / self._two_variances - entropy_scale * neg_kl

    def loss_and_gradient(self, q, target, mask, neg_kl, entropy_scale) -> tuple:
        """(``loss``, d loss / dq, d loss / d neg_kl), sharing their work."""
        squared, dq = squared_td_loss_and_gradient(q, target, mask)
        loss = squared / self._two_variances - entropy_scale * neg_kl  # as ``loss`` rounds
        return loss, dq.div_(self._two_variances.view(-1, 1, 1)), -entropy_scale


def project(target_atoms: torch.Tensor, probs: torch.Tensor, atoms: torch.Tensor) -> torch.Tensor:
    """C51's projection of sum_i probs_i delta(target_atoms_i) onto ``atoms``.

    Bellemare et al. (2017), Algorithm 1: each mass splits between the two atoms around it, in
    proportion to closeness; mass beyond the support goes to its end atom. Shapes (..., M); the
    masses' sum is kept.
    """
    v_min, v_max, count = float(atoms[0]), float(atoms[-1]), atoms.numel()
    position = (target_atoms.clamp(v_min, v_max) - v_min) / ((v_max - v_min) / (count - 1))
    position = position.expand_as(probs)
    lower, upper = position.floor(), position.ceil()
    on_atom = (lower == upper).to(probs.dtype)  # the whole mass stays on that atom
    projected = torch.zeros_like(probs)
    projected.scatter_add_(-1, lower.long(), probs * (upper - position + on_atom))
    projected.scatter_add_(-1, upper.long().clamp_(max=count - 1), probs * (position - lower))
    return projected


@dataclass(frozen=True)
class CategoricalReturn:
    """Z(s, a) = sum_i p_i(s, a) delta(z_i) over fixed atoms z_1 < ... < z_M.

    Bellemare et al. (2017): p = softmax of the network's M outputs per action; the loss is the
    cross-entropy to the projected target. ``regularized`` adds GE's KL(q || p) / |B|
    (``ge-categorical``: eq. (7) with a categorical likelihood). Acting and the target's a' read
    the mean sum_i p_i z_i.
    """

    num_atoms: int
    v_min: float
    v_max: float
    regularized: bool = False
    noisy = False

    @property
    def outputs_per_action(self) -> int:
        """M logits per action."""
        return self.num_atoms

    @functools.cached_property
    def atoms(self) -> torch.Tensor:
        """The support z_1 .. z_M, evenly spaced over [v_min, v_max], shape (M,)."""
        return torch.linspace(self.v_min, self.v_max, self.num_atoms)

    def _probs(self, out: torch.Tensor) -> torch.Tensor:
        """Outputs (..., A M) as probabilities (..., A, M)."""
        return torch.softmax(out.unflatten(-1, (-1, self.num_atoms)), dim=-1)

    def values(self, out: torch.Tensor) -> torch.Tensor:
        """The mean of each action's distribution, (..., A M) -> (..., A)."""
        return self._probs(out) @ self.atoms.to(out.dtype)

    def td_target(self, reward, terminated, gamma, next_out, noise) -> torch.Tensor:
        """The projected law of r + gamma (1 - terminated) z, z ~ Z_theta-(s', a'): (S, B, K, M).

        a' is the argmax of the mean under theta-.
        """
        probs, atoms = self._probs(next_out), self.atoms.to(next_out.dtype)  # (S, B, K, A, M)
        best = (probs @ atoms).argmax(dim=-1)  # (S, B, K)
        index = best[..., None, None].expand(*best.shape, 1, self.num_atoms)
        next_probs = probs.gather(-2, index).squeeze(-2)
        bootstrap = gamma * (1.0 - terminated)
        target_atoms = reward[..., None, None] + bootstrap[..., None, None] * atoms
        return project(target_atoms, next_probs, atoms)

    def loss(self, q, target, mask, neg_kl, entropy_scale) -> torch.Tensor:
        """Mean over minibatch and heads of CE(target, softmax(q)), (- entropy_scale neg_kl)."""
        cross_entropy = -(target * torch.log_softmax(q, dim=-1)).sum(dim=-1)
        loss = (cross_entropy * mask).sum(dim=(1, 2)) / mask.sum(dim=(1, 2)).clamp(min=1)
        return loss - entropy_scale * neg_kl if self.regularized else loss

    def loss_and_gradient(self, q, target, mask, neg_kl, entropy_scale) -> tuple:
        """(``loss``, d loss / d logits = (softmax - target) mask / count, d loss / d neg_kl)."""
        log_probs = torch.log_softmax(q, dim=-1)
        count = mask.sum(dim=(1, 2)).clamp(min=1)
        cross_entropy = -(target * log_probs).sum(dim=-1)
        loss = (cross_entropy * mask).sum(dim=(1, 2)) / count
        weight = (mask / count.view(-1, 1, 1))[..., None]
        dq = log_probs.exp_().sub_(target).mul_(weight)
        if not self.regularized:
            return loss, dq, None
        return loss - entropy_scale * neg_kl, dq, -entropy_scale
