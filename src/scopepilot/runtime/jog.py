"""Jog commands: the operator's manual lens moves (zoom in and out, pan), and the keys that give them.

Clinical scope holders are mostly driven this way. A jog is a motion mode of the
supervisor (:attr:`~scopepilot.runtime.states.MotionMode.JOG`), so it goes through the same
safety layer as tracking; this module only names the moves and maps held keys to one.

The default map suits a three-pedal foot switch that enumerates as a keyboard (the common
USB pedals send ``a``, ``b``, ``c``: the middle pedal ``b`` is the hold-to-enable key of
:class:`~scopepilot.runtime.operator_input.OperatorInputConfig`, the outer pedals zoom) and
a keyboard beside it (arrows pan, Page Up / Page Down zoom). Key names are Linux evdev's
(``KEY_*``, ``/usr/include/linux/input-event-codes.h``).
"""

from __future__ import annotations

from enum import Enum
from typing import Iterable, Mapping


class JogCommand(str, Enum):
    """One manual move of the lens, in the camera frame (OpenCV's: x right, y down, z forward)."""

    ZOOM_IN = "zoom_in"
    """Insert the scope along its shaft (+z): the view closes in."""
    ZOOM_OUT = "zoom_out"
    """Withdraw the scope along its shaft (−z)."""
    PAN_LEFT = "pan_left"
    """Move the view left (−x)."""
    PAN_RIGHT = "pan_right"
    """Move the view right (+x)."""
    PAN_UP = "pan_up"
    """Move the view up (−y)."""
    PAN_DOWN = "pan_down"
    """Move the view down (+y)."""


JOG_DIRECTIONS: dict[JogCommand, tuple[float, float, float]] = {
    JogCommand.ZOOM_IN: (0.0, 0.0, 1.0),
    JogCommand.ZOOM_OUT: (0.0, 0.0, -1.0),
    JogCommand.PAN_LEFT: (-1.0, 0.0, 0.0),
    JogCommand.PAN_RIGHT: (1.0, 0.0, 0.0),
    JogCommand.PAN_UP: (0.0, -1.0, 0.0),
    JogCommand.PAN_DOWN: (0.0, 1.0, 0.0),
}
"""Unit direction of each jog in the camera frame (dimensionless); the loop scales it by its jog speed (m/s)."""

DEFAULT_JOG_KEYS: dict[str, JogCommand] = {
    "KEY_C": JogCommand.ZOOM_IN,        # right pedal
    "KEY_A": JogCommand.ZOOM_OUT,       # left pedal
    "KEY_PAGEUP": JogCommand.ZOOM_IN,
    "KEY_PAGEDOWN": JogCommand.ZOOM_OUT,
    "KEY_LEFT": JogCommand.PAN_LEFT,
    "KEY_RIGHT": JogCommand.PAN_RIGHT,
    "KEY_UP": JogCommand.PAN_UP,
    "KEY_DOWN": JogCommand.PAN_DOWN,
}
"""The documented default key map (docs/runtime.md, "Jog keys"); a setup may replace it."""


def jog_command(held_keys: Iterable[str], key_map: Mapping[str, JogCommand] = DEFAULT_JOG_KEYS) -> JogCommand | None:
    """The jog the held keys ask for, or ``None``.

    Parameters
    ----------
    held_keys : iterable of str
        Names of the keys held now (e.g. :meth:`HeldKeys.held`).
    key_map : mapping of str to JogCommand
        Which key gives which jog.

    Returns
    -------
    JogCommand or None
        The one jog every held jog key agrees on; ``None`` when no jog key is held or when
        keys asking for *different* jogs are held together: a stuck key plus a fresh press
        must never move the lens in a direction nobody chose.

    Examples
    --------
    >>> jog_command({"KEY_C", "KEY_B"}).value
    'zoom_in'
    >>> jog_command({"KEY_LEFT", "KEY_RIGHT"}) is None
    True
    """
    asked = {key_map[k] for k in held_keys if k in key_map}
    return asked.pop() if len(asked) == 1 else None


def agreed_jog(*commands: JogCommand | None) -> JogCommand | None:
    """The one jog several inputs agree on (pedal keys, the console), ``None`` when none or when they differ.

    Examples
    --------
    >>> agreed_jog(None, JogCommand.PAN_UP).value
    'pan_up'
    >>> agreed_jog(JogCommand.PAN_UP, JogCommand.ZOOM_IN) is None
    True
    """
    asked = {c for c in commands if c is not None}
    return asked.pop() if len(asked) == 1 else None


def markdown_key_map(key_map: Mapping[str, JogCommand] = DEFAULT_JOG_KEYS) -> str:
    """The key map as the Markdown table docs/runtime.md prints (a test keeps the two equal)."""
    lines = ["| key | jog |", "|---|---|"]
    lines += [f"| `{key}` | `{command.value}` |" for key, command in key_map.items()]
    return "\n".join(lines)


__all__ = ["JogCommand", "JOG_DIRECTIONS", "DEFAULT_JOG_KEYS", "jog_command", "agreed_jog", "markdown_key_map"]
