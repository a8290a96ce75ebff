"""How every subcommand reports bad input: one line, naming the field and the fix, never a traceback.

User text (file names, field values) can hold square brackets, which Rich would read as
markup and swallow (``[nope].yaml`` printed as ``.yaml``); everything printed here is
escaped first. Pydantic's errors are reduced to ``field: message`` lines, without the
documentation URLs and input dumps of its default text.
"""

from __future__ import annotations

import math
from typing import NoReturn

import typer
from pydantic import ValidationError
from rich.console import Console
from rich.markup import escape

#: one console for error lines: stderr, wide enough that a message is never wrapped mid-word
err_console = Console(stderr=True, soft_wrap=True)


def fail(message: str, code: int = 2) -> NoReturn:
    """Print ``error: message`` (user text escaped) on stderr and exit with ``code``."""
    err_console.print(f"[red]error:[/red] {escape(str(message))}")
    raise typer.Exit(code=code)


def warn(message: str) -> None:
    """Print ``warning: message`` (escaped) on stderr."""
    err_console.print(f"[yellow]warning:[/yellow] {escape(str(message))}")


def validation_message(err: ValidationError, prefix: str = "", rename: dict[str, str] | None = None) -> str:
    """``field: message`` for each error of ``err``, joined by ``; ``, without pydantic's URLs.

    ``prefix`` is put before every field path (``"space_vector.profile."``); ``rename`` maps a
    model field to the option the user typed (``{"r_px": "--r"}``).
    """
    rename = rename or {}
    parts = []
    for e in err.errors():
        loc = ".".join(str(p) for p in e["loc"])
        field = rename.get(loc, f"{prefix}{loc}" if loc else prefix.rstrip(".") or "(value)")
        parts.append(f"{field}: {e['msg'].removeprefix('Value error, ')}")
    return "; ".join(parts)


def finite_option(value: float | None, option: str, *, positive: bool = False) -> float | None:
    """``value`` unchanged, or :func:`fail` when it is NaN/infinite (or not > 0 with ``positive``)."""
    if value is None:
        return None
    if not math.isfinite(value):
        fail(f"{option}: must be a finite number, got {value}")
    if positive and value <= 0:
        fail(f"{option}: must be greater than 0, got {value}")
    return value
