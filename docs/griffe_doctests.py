"""A griffe extension for the API pages: a bare doctest in a docstring renders as code.

Google style puts examples under ``Example:``, which mkdocstrings renders as code; a doctest
written straight into a docstring's text would otherwise be read as Markdown (``>>>`` a
quotation, ``['a', 'b']`` a link). Each run of lines starting at ``>>>``, up to the next blank
line, is fenced as a ``pycon`` block; the docstrings themselves (and their doctests) are
unchanged.
"""

from __future__ import annotations

from typing import Any

import griffe


def fence_doctests(text: str) -> str:
    """``text`` with each unindented doctest block (``>>>`` to the next blank line) fenced."""
    lines, out, i = text.split("\n"), [], 0
    while i < len(lines):
        if not lines[i].startswith(">>>"):
            out.append(lines[i])
            i += 1
            continue
        out.append("```pycon")
        while i < len(lines) and lines[i].strip():
            out.append(lines[i])
            i += 1
        out.append("```")
    return "\n".join(out)


class BareDoctests(griffe.Extension):
    """Fence the bare doctests of every docstring griffe loads."""

    def on_instance(self, *, obj: griffe.Object, **kwargs: Any) -> None:
        """Rewrite ``obj``'s docstring text before it is parsed."""
        if obj.docstring is not None:
            obj.docstring.value = fence_doctests(obj.docstring.value)
