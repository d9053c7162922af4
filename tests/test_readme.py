"""The README's and the docs pages' Python examples run as written, and the README's tables name
every algorithm row and every config field (with only algorithms that exist)."""

import dataclasses
import re
from pathlib import Path

import pytest

from ge_agents import ALGORITHMS, LearnerConfig

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
PAGES = [README, *sorted((ROOT / "docs").glob("*.md"))]


def python_blocks(path: Path) -> list[str]:
    """The ```python blocks of a Markdown file (```py blocks are shown, not run)."""
    return re.findall(r"```python\n(.*?)```", path.read_text(), flags=re.DOTALL)


def table(heading: str) -> list[list[str]]:
    """The cells of the first table under the README's ``heading`` line, header row dropped."""
    text = README.read_text().split(heading + "\n", 1)[1]
    lines = [line for line in text.split("\n\n| ", 1)[1].split("\n\n", 1)[0].splitlines()]
    rows = ["| " + lines[0], *lines[2:]]
    return [[cell.strip() for cell in row.strip("|").split(" | ")] for row in rows][1:]


def test_readme_has_python_blocks():
    assert python_blocks(README)


@pytest.mark.parametrize("path", PAGES, ids=lambda p: p.name)
def test_python_blocks_run(path):
    for block in python_blocks(path):
        exec(compile(block, str(path), "exec"), {})


def test_agent_table_has_one_row_per_algorithm():
    names = [
        re.fullmatch(r"`(.+)`", row[0]).group(1)
        for row in table("## Agents: one learner, every algorithm a row")
    ]
    assert names == list(ALGORITHMS)


def test_config_table_names_every_field_and_only_real_algorithms():
    rows = table("### Configuration")
    fields = [name for row in rows for name in re.findall(r"`(\w+)`", row[0])]
    assert sorted(fields) == sorted(f.name for f in dataclasses.fields(LearnerConfig))
    for row in rows:
        used_by = row[2]
        while "(" in used_by:  # drop the remarks, innermost parentheses first
            used_by = re.sub(r"\([^()]*\)", "", used_by)
        used_by = used_by.strip()
        if used_by != "all":
            assert {name.strip() for name in used_by.split(",")} <= set(ALGORITHMS), row
