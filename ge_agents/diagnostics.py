"""The learner's training log entry per seed: mean loss, mean |Q|, dead units, widths of q.

Logging reads the learner and draws no random numbers: a logged run is the run unlogged.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
import torch

if TYPE_CHECKING:
    from ge_agents.learner import Learner
    from ge_agents.networks import QNetwork

RECENT_STATES = 256
"""Stored transitions the training log's mean |Q| is measured on."""
DEAD_UNIT_STATES = 2000
"""Stored transitions a hidden unit must stay off on to count as dead in the training log."""


class Diagnostics:
    """Each seed's losses since its last entry, and the mean |Q| of the last entries."""

    def __init__(self, num_seeds: int):
        self.loss_sums, self.loss_counts = np.zeros(num_seeds), np.zeros(num_seeds)
        self.forget_values()

    def add(self, losses: np.ndarray) -> None:
        """Count one update's losses (S,)."""
        self.loss_sums += losses
        self.loss_counts += 1

    def __setstate__(self, state: dict) -> None:
        """An unpickled log (a checkpoint's) recomputes its kept values: they are a cache.

        One pickled by an earlier version kept the mean |Q| alone.
        """
        self.__dict__.update(state)
        self.forget_values()

    def forget_values(self) -> None:
        """Drop the kept mean |Q| (after a load, the counters that key it may repeat)."""
        self._values: tuple = (None, None)
        """((env_steps, updates), (every seed's mean |Q|, dead units)): one pass serves every
        seed's entry."""

    @torch.no_grad()
    def entry(self, learner: Learner, i: int) -> dict[str, float]:
        """Seed i's entry, and a fresh start of its loss average.

        ``loss``: the mean loss over the updates since the last entry (NaN if none);
        ``mean_abs_q``: the mean |Q| under the mean theta over the seed's last
        ``RECENT_STATES`` transitions, every action's value (a critic's: the stored action's;
        NaN before any transition); ``dead_units_<l>``: the share of hidden layer l's units
        that none of its last ``DEAD_UNIT_STATES`` transitions activates under the mean theta
        (units that have stopped carrying anything; NaN before any transition); and the
        ``widths`` of q.
        """
        count = self.loss_counts[i]
        entry = {"loss": self.loss_sums[i] / count if count else float("nan")}
        self.loss_sums[i], self.loss_counts[i] = 0.0, 0
        hidden = len(learner.online.layers) - 1
        entry["mean_abs_q"] = float("nan")
        entry |= {f"dead_units_{layer}": float("nan") for layer in range(hidden)}
        if len(learner.buffer):
            key = (learner.env_steps, learner.updates)
            if self._values[0] != key:
                stored = len(learner.buffer)
                self._values = (
                    key,
                    (
                        learner.mean_abs_q(min(stored, RECENT_STATES)),
                        learner.dead_units(min(stored, DEAD_UNIT_STATES)),
                    ),
                )
            mean_abs_q, dead = self._values[1]
            entry["mean_abs_q"] = float(mean_abs_q[i])
            entry |= {f"dead_units_{layer}": float(share) for layer, share in enumerate(dead[i])}
        return {**entry, **widths(learner.online, i)}


def widths(network: QNetwork, i: int) -> dict[str, float]:
    """Seed i's ``sigma_theta_<l>``, the mean weight std |sigma| of layer l, and the largest.

    Empty for a q without scales. (NoisyNet learns sigma directly, and a sigma below 0 is the
    std |sigma|.) So the widths of every GE run can be watched.
    """
    _, scales, all_scales, _ = network.cached_params()
    if all_scales.numel() == 0:
        return {}
    entry = {}
    for layer, layer_scales in enumerate(scales):
        sigmas = [v[i].flatten() for k, v in layer_scales.items() if k.endswith("_sigma")]
        values = torch.cat(sigmas)  # the cache also holds the variances sigma^2
        entry[f"sigma_theta_{layer}"] = float(values.abs().mean())
    entry["sigma_theta_max"] = float(all_scales[i].abs().max())
    return entry
