"""Replay storage for S seeds in lockstep: one buffer per seed, as arrays with a seed axis."""

from __future__ import annotations

import numpy as np

INITIAL_CAPACITY = 1024


class ReplayBuffer:
    """S ring buffers of (obs, action, reward, next_obs, terminated, mask) that grow as needed.

    Storage starts small and doubles up to ``capacity`` transitions per seed, so a short run never
    allocates the 1e6 default. Every seed adds one transition per lockstep step, so all seeds hold
    the same number; each seed samples its minibatch with its own ``np.random.Generator``.
    """

    def __init__(self, num_seeds: int, capacity: int, obs_dim: int, num_heads: int):
        self.num_seeds, self.capacity = num_seeds, capacity
        self.size, self.cursor = 0, 0
        shapes = {
            "obs": ((obs_dim,), np.float32),
            "action": ((), np.int64),
            "reward": ((), np.float32),
            "next_obs": ((obs_dim,), np.float32),
            "terminated": ((), np.float32),
            "mask": ((num_heads,), np.float32),
        }
        start = min(capacity, INITIAL_CAPACITY)
        self.data = {
            k: np.zeros((num_seeds, start, *shape), dtype) for k, (shape, dtype) in shapes.items()
        }

    def __len__(self) -> int:
        return self.size

    def _grow(self) -> None:
        """Double the storage (up to ``capacity``) once it is full and may still grow."""
        allocated = self.data["obs"].shape[1]
        if self.size < allocated or allocated >= self.capacity:
            return
        new = min(2 * allocated, self.capacity)
        for key, array in self.data.items():
            grown = np.zeros((self.num_seeds, new, *array.shape[2:]), array.dtype)
            grown[:, :allocated] = array
            self.data[key] = grown

    def add(self, **transition: np.ndarray) -> None:
        """Store one transition per seed; each value has a leading axis of size S."""
        self._grow()
        for key, value in transition.items():
            self.data[key][:, self.cursor] = value
        self.cursor = (self.cursor + 1) % self.capacity
        self.size = min(self.size + 1, self.capacity)

    def sample(self, batch_size: int, rngs: list[np.random.Generator]) -> dict[str, np.ndarray]:
        """Draw ``batch_size`` transitions per seed, with replacement: arrays (S, B, ...)."""
        index = np.stack([rng.integers(0, self.size, batch_size) for rng in rngs])
        seeds = np.arange(self.num_seeds)[:, None]
        return {key: array[seeds, index] for key, array in self.data.items()}
