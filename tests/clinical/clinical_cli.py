"""Assertions on what a user sees from the CLI."""

from __future__ import annotations

PROGRESS_BARS = ("videos ", "frames ")


def assert_one_line_error(res, *needles: str, code: int = 2) -> str:
    """Exit ``code``, one stderr line besides the progress bars, ``error: ...`` holding every needle."""
    lines = [ln for ln in res.stderr.splitlines() if ln.strip() and not ln.startswith(PROGRESS_BARS)]
    assert res.exit_code == code, res.output
    assert len(lines) == 1 and lines[0].startswith("error: "), res.stderr
    for needle in needles:
        assert needle in lines[0], lines[0]
    assert "Traceback" not in res.output
    return lines[0]
