"""The built-in protocols' files, found without importing torch (``ge-eval list`` is instant)."""

from __future__ import annotations

from importlib import resources
from pathlib import Path

import yaml


def _folder():
    return resources.files("eval_protocols") / "protocols"


def builtin_names() -> list[str]:
    """The names of the protocols shipped with the package."""
    return sorted(
        p.name.removesuffix(".yaml") for p in _folder().iterdir() if p.name.endswith(".yaml")
    )


def builtin_path(name: str) -> Path:
    """The file of built-in protocol ``name``."""
    return Path(str(_folder() / f"{name}.yaml"))


def builtin_descriptions() -> dict[str, str]:
    """Name -> description of each built-in protocol, read from its file (not validated)."""
    return {
        name: yaml.safe_load(builtin_path(name).read_text()).get("description", "")
        for name in builtin_names()
    }
