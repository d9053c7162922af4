"""A Gaussian multi-armed bandit with known noise (Section 5.1 of the paper)."""

from __future__ import annotations

from collections.abc import Sequence

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from ge_envs._checks import PlainSpec, check_int

DEFAULT_ARMS = 10


class GaussianBanditEnv(PlainSpec, gym.Env):
    """K arms whose rewards are Gaussian with unknown means and a known standard deviation.

    ## Description
    The bandit of Section 5.1: with a tabular parameter (one mean per arm), GE's parameter
    distribution is the exact conjugate posterior, so GE is Thompson sampling.

    ## Observation Space
    ``Box(0, 1, (1,), float32)``, always ``[0.]``: a bandit has no state.

    ## Action Space
    ``Discrete(k)``: the arm to pull. Any other action raises ``ValueError``.

    ## Transition Dynamics
    None: every episode is one pull.

    ## Reward
    A draw from N(means[a], sigma^2).

    ## Starting State
    The arm means are drawn from N(0, 1) with ``np_random`` at the first ``reset`` and at every
    ``reset(seed=...)``; an unseeded ``reset`` keeps them, so one problem spans many episodes.
    With ``means=`` given they never change.

    ## Episode End
    After one step, with ``terminated=True``. ``info["regret"]`` is the best mean minus the
    pulled arm's mean.

    ## Arguments
    - ``k``: number of arms, an integer >= 1 (default 10, or ``len(means)``).
    - ``means``: optional fixed arm means, a sequence of length ``k``.
    - ``sigma``: the reward noise's standard deviation, > 0 (default 1.0).

    ## Version History
    - v0: initial version.

    Example:
        >>> import gymnasium as gym
        >>> import ge_envs
        >>> env = gym.make("GaussianBandit-v0", means=[0.0, 1.0], sigma=0.5)
        >>> obs, info = env.reset(seed=0)
        >>> obs, reward, terminated, truncated, info = env.step(1)
        >>> terminated, info["regret"]
        (True, 0.0)
    """

    metadata = {"render_modes": []}

    def __init__(
        self,
        k: int | None = None,
        means: Sequence[float] | None = None,
        sigma: float = 1.0,
        render_mode: str | None = None,
    ):
        if render_mode is not None:
            raise ValueError(
                f"render_mode must be None (the bandit draws nothing), got {render_mode!r}"
            )
        self.render_mode = None
        if k is None:
            k = DEFAULT_ARMS if means is None else len(means)
        self.k = check_int("k", k, minimum=1)
        if isinstance(sigma, bool) or not isinstance(sigma, int | float) or not sigma > 0:
            raise ValueError(f"sigma must be a number > 0, got {sigma!r}")
        if means is not None and len(means) != k:
            raise ValueError(f"means must have length k={k}, got length {len(means)}")
        if means is not None and not np.isfinite(np.asarray(means, dtype=np.float64)).all():
            raise ValueError(f"means must be finite numbers, got {list(means)!r}")
        self.sigma = float(sigma)
        self.fixed_means = None if means is None else np.asarray(means, dtype=np.float64)
        self.means = self.fixed_means
        self.observation_space = spaces.Box(0.0, 1.0, (1,), np.float32)
        self.action_space = spaces.Discrete(self.k)

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        """Start a one-pull episode; redraw the means on the first or a seeded reset."""
        super().reset(seed=seed)
        if self.fixed_means is None and (self.means is None or seed is not None):
            self.means = self.np_random.normal(0.0, 1.0, self.k)
        return np.zeros(1, dtype=np.float32), {}

    def step(self, action):
        """Pull arm ``action``; the episode ends at once."""
        if not self.action_space.contains(action):
            raise ValueError(f"action must be an arm in 0..{self.k - 1}, got {action!r}")
        mean = self.means[int(action)]
        reward = float(self.np_random.normal(mean, self.sigma))
        info = {"regret": float(self.means.max() - mean)}
        return np.zeros(1, dtype=np.float32), reward, True, False, info
