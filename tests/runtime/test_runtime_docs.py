"""docs/runtime.md prints the tables the code runs: transitions, modes of the states, default jog keys."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from scopepilot.runtime.jog import markdown_key_map
from scopepilot.runtime.transitions import markdown_modes, markdown_table

DOC = Path(__file__).resolve().parents[2] / "docs" / "runtime.md"
REGENERATE = 'python -c "from scopepilot.runtime.transitions import *; print(markdown_table())"'


def _section(name: str) -> str:
    text = DOC.read_text(encoding="utf-8")
    found = re.search(rf"<!-- {name}:begin -->\n(.*?)\n<!-- {name}:end -->", text, flags=re.S)
    assert found, f"docs/runtime.md has no {name} section"
    return found.group(1).strip()


@pytest.mark.parametrize("name, generate", [("runtime-transitions", markdown_table), ("runtime-modes", markdown_modes),
                                            ("runtime-jog-keys", markdown_key_map)])
def test_the_documented_table_is_the_one_the_code_runs(name, generate):
    assert _section(name) == generate(), f"docs/runtime.md's {name} drifted from the code; regenerate ({REGENERATE})"


def test_the_transition_table_has_one_line_per_row_in_order():
    from scopepilot.runtime.transitions import TRANSITIONS

    numbers = [int(line.split("|")[1]) for line in _section("runtime-transitions").splitlines()[2:]]
    assert numbers == list(range(1, len(TRANSITIONS) + 1))
