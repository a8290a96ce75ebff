"""Option parsers that fail in one line: typer's own errors for a bad number or choice are a multi-line box.

These give the one-line ``error: --width: ...`` of :func:`scopepilot.cli.errors.fail`
(exit code 2) instead; pass them as ``typer.Option(..., parser=int_parser(...))``.
"""

from __future__ import annotations

import math
from typing import Callable

from scopepilot.cli.errors import fail


def int_parser(option: str, low: int, high: int, unit: str) -> Callable[[str], int]:
    """A typer ``parser`` for a whole number in ``[low, high]``; anything else fails in one line.

    NaN, inf, ``1e9`` or ``12.5`` are refused by name: a pixel count or a worker count is
    a whole number, and a silently truncated float would hide a typo.
    """
    def parse(text: str) -> int:
        if isinstance(text, int):  # typer passes defaults through unparsed
            return text
        value = text.strip()
        digits = value[1:] if value[:1] in "+-" else value
        if not (digits.isascii() and digits.isdigit()):
            fail(f"{option}: must be a whole number of {unit} from {low} to {high}, got {text!r}")
        number = int(value)
        if not low <= number <= high:
            fail(f"{option}: must be from {low} to {high} {unit}, got {number}")
        return number
    return parse


def choice_parser(option: str, choices: tuple[str, ...]) -> Callable[[str], str]:
    """A typer ``parser`` for one of ``choices`` (case-insensitive); anything else fails in one line."""
    def parse(text: str) -> str:
        value = str(text).strip().lower()
        if value not in choices:
            fail(f"{option}: must be one of {', '.join(choices)}, got {text!r}")
        return value
    return parse


def six_angles_deg(option: str, text: str, joints: str = "") -> list[float]:
    """Six finite joint angles in degrees, separated by commas (``joints``: how to name them,
    e.g. ``" (J1…J6)"``); anything else fails in one line naming ``option``."""
    try:
        values = [float(v) for v in text.split(",")]
    except ValueError:
        fail(f"{option}: six numbers in degrees separated by commas, got {text!r}")
    if len(values) != 6 or not all(math.isfinite(v) for v in values):
        fail(f"{option}: six finite angles in degrees{joints}, got {text!r}")
    return values
