"""Argument checks shared by the environments: errors name the argument and what is allowed."""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np
from gymnasium.envs.registration import EnvSpec


def check_int(name: str, value: Any, minimum: int) -> int:
    """Return ``value`` as an int; raise ``ValueError`` unless it is an integer >= ``minimum``."""
    if isinstance(value, bool) or not isinstance(value, int | np.integer) or value < minimum:
        raise ValueError(f"{name} must be an integer >= {minimum}, got {value!r}")
    return int(value)


def check_choice(name: str, value: Any, allowed: tuple) -> Any:
    """Return ``value``, or raise ``ValueError`` if it is not one of ``allowed``."""
    if value not in allowed:
        raise ValueError(f"{name} must be one of {allowed}, got {value!r}")
    return value


def _plain(value: Any) -> Any:
    """``value`` with numpy numbers and arrays (also inside lists) made plain Python ones."""
    if isinstance(value, np.generic | np.ndarray):
        return value.tolist()
    if isinstance(value, list | tuple):
        return type(value)(_plain(v) for v in value)
    return value


class PlainSpec:
    """Keeps ``spec.kwargs`` plain Python, so ``spec.to_json()`` works after ``n=np.int64(5)``.

    ``gym.make`` stores the keyword arguments it was given in the spec as they are; numpy
    values there would make the spec unserialisable.
    """

    _spec: EnvSpec | None = None

    @property
    def spec(self) -> EnvSpec | None:
        return self._spec

    @spec.setter
    def spec(self, value: EnvSpec | None) -> None:
        if value is not None:
            kwargs = {key: _plain(v) for key, v in value.kwargs.items()}
            value = dataclasses.replace(value, kwargs=kwargs)
        self._spec = value
