"""A griffe extension for the API pages: a doctest in a docstring's text renders as code.

Google style's ``Examples:`` section is parsed by mkdocstrings, which renders its doctests as
code; a doctest anywhere else (straight in the text, or under ``Example:``, which is not that
section but an admonition) would be read as Markdown: ``>>>`` a nested quotation, ``['a', 'b']``
a cross-reference. Each such run of doctest lines, from ``>>>`` to the next blank line, is fenced
as a ``pycon`` block at its own indentation; the docstrings themselves (and their doctests) are
unchanged.
"""

from __future__ import annotations

from typing import Any

import griffe


def fence_doctests(text: str) -> str:
    """``text`` with each doctest block outside an ``Examples:`` section fenced as code."""
    lines, out, i = text.split("\n"), [], 0
    in_examples = False
    while i < len(lines):
        line = lines[i]
        stripped = line.lstrip()
        if line and not line[0].isspace():
            in_examples = line.rstrip() == "Examples:"
        if in_examples or not stripped.startswith(">>>"):
            out.append(line)
            i += 1
            continue
        indent = line[: len(line) - len(stripped)]
        out.append(indent + "```pycon")
        while i < len(lines) and lines[i].strip() and lines[i].startswith(indent):
            out.append(lines[i])
            i += 1
        out.append(indent + "```")
    return "\n".join(out)


class BareDoctests(griffe.Extension):
    """Fence the bare doctests of every docstring griffe loads."""

    def on_instance(self, *, obj: griffe.Object, **kwargs: Any) -> None:
        """Rewrite ``obj``'s docstring text before it is parsed."""
        if obj.docstring is not None:
            obj.docstring.value = fence_doctests(obj.docstring.value)
