"""Replay storage for S seeds in lockstep: one buffer per seed, as arrays with a seed axis."""

from __future__ import annotations

import numpy as np

INITIAL_CAPACITY = 1024


class ReplayBuffer:
    """S ring buffers of (obs, action, reward, next_obs, terminated, mask) that grow as needed.

    Storage starts small and doubles up to ``capacity`` transitions per seed, so a short run never
    allocates the 1e6 default. Every seed adds one transition per lockstep step, so all seeds hold
    the same number; each seed samples its minibatch with its own ``np.random.Generator``.

    A transition is one float32 row of all its fields side by side (a discrete action as a float,
    exact below 2**24), so storing a step is one write and drawing a minibatch one ``np.take``
    over the rows of every seed; ``data`` gives per-field views of that storage. With
    ``action_dim`` the actions are continuous vectors of that size, kept as floats.
    """

    def __init__(
        self,
        num_seeds: int,
        capacity: int,
        obs_dim: int,
        num_heads: int,
        action_dim: int | None = None,
    ):
        self.num_seeds, self.capacity = num_seeds, capacity
        self.size, self.cursor = 0, 0
        self.discrete = action_dim is None
        widths = {
            "obs": obs_dim,
            "action": 1 if self.discrete else action_dim,
            "reward": 1,
            "next_obs": obs_dim,
            "terminated": 1,
            "mask": num_heads,
        }
        self.columns, start = {}, 0
        for key, width in widths.items():
            self.columns[key] = slice(start, start + width)
            start += width
        self.row_width = start
        self._allocate(min(capacity, INITIAL_CAPACITY))

    def _allocate(self, transitions: int) -> None:
        """Make storage for ``transitions`` per seed, keeping what is stored."""
        old = getattr(self, "storage", None)
        self.storage = np.zeros((self.num_seeds, transitions, self.row_width), np.float32)
        if old is not None:
            self.storage[:, : old.shape[1]] = old
        self._view_fields()

    def _view_fields(self) -> None:
        """Make ``data``, the per-field views of the storage."""
        scalars = ("action", "reward", "terminated") if self.discrete else ("reward", "terminated")
        self.data = {
            key: self.storage[..., cols.start] if key in scalars else self.storage[..., cols]
            for key, cols in self.columns.items()
        }

    def __getstate__(self) -> dict:
        """Pickle the storage without ``data``: numpy unpickles a view as a copy of its own."""
        return {key: value for key, value in self.__dict__.items() if key != "data"}

    def __setstate__(self, state: dict) -> None:
        """Unpickle, making ``data`` views of the storage again (from older pickles too)."""
        self.__dict__.update(state)
        self._view_fields()

    def __len__(self) -> int:
        return self.size

    def _grow(self) -> None:
        """Double the storage (up to ``capacity``) once it is full and may still grow."""
        allocated = self.storage.shape[1]
        if self.size < allocated or allocated >= self.capacity:
            return
        self._allocate(min(2 * allocated, self.capacity))

    def add(self, **transition: np.ndarray) -> None:
        """Store one transition per seed; each value has a leading axis of size S."""
        self._grow()
        row = self.storage[:, self.cursor]
        for key, value in transition.items():
            row[:, self.columns[key]] = np.reshape(value, (self.num_seeds, -1))
        self.cursor = (self.cursor + 1) % self.capacity
        self.size = min(self.size + 1, self.capacity)

    def latest(self, key: str, count: int) -> np.ndarray:
        """The last ``count`` values of field ``key`` per seed, newest first: (S, count, ...)."""
        rows = (self.cursor - 1 - np.arange(count)) % self.storage.shape[1]
        return self.data[key][:, rows]

    def sample(self, batch_size: int, rngs: list[np.random.Generator]) -> dict[str, np.ndarray]:
        """Draw ``batch_size`` transitions per seed, with replacement: arrays (S, B, ...).

        The arrays are views of one gathered block; a discrete ``action`` is int64 (S, B).
        """
        S, allocated = self.num_seeds, self.storage.shape[1]
        index = np.stack([rng.integers(0, self.size, batch_size) for rng in rngs])
        index += np.arange(0, S * allocated, allocated)[:, None]  # row of seed s in the flat view
        rows = np.take(self.storage.reshape(S * allocated, -1), index, axis=0)
        batch = {key: rows[..., cols] for key, cols in self.columns.items()}
        for key in ("reward", "terminated"):
            batch[key] = batch[key][..., 0]
        if self.discrete:
            batch["action"] = batch["action"][..., 0].astype(np.int64)
        return batch
