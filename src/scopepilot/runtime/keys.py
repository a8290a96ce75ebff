"""Key events and the set of keys held, independent of the device that produced them.

A foot pedal that enumerates as a keyboard, and a keyboard, both report key-down,
key-up and key-repeat events (evdev values 1, 0, 2). :class:`HeldKeys` folds such a
stream into "which keys are held now". It never reads a device:
:mod:`scopepilot.runtime.evdev_keys` turns a Linux input device into :class:`KeyEvent`
objects, and the tests inject the same objects with explicit times.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import Enum
from typing import Iterable


class KeyAction(str, Enum):
    """What happened to a key, or to the device."""

    DOWN = "down"
    UP = "up"
    REPEAT = "repeat"
    """The kernel's auto-repeat of a held key: keeps it held, never presses it."""
    DEVICE_LOST = "device_lost"
    """The device disappeared (unplugged, permission lost): every key reads as released."""


@dataclass(frozen=True)
class KeyEvent:
    """One key event.

    Parameters
    ----------
    key : str
        The key's evdev name (``"KEY_B"``); empty for :attr:`KeyAction.DEVICE_LOST`.
    action : KeyAction
        Down, up, repeat, or the device lost.
    time : float
        When it was read, on the control loop's monotonic clock (s).
    """

    key: str
    action: KeyAction
    time: float


class HeldKeys:
    """The keys held now, from a stream of :class:`KeyEvent`.

    Only a key-down presses a key. A repeat keeps a held key held but does not press a
    released one: after a device loss or a resync released it, the operator must lift and
    press again, as with an industrial enabling switch. Events must be applied in the order
    they were read.

    Examples
    --------
    >>> keys = HeldKeys()
    >>> keys.apply([KeyEvent("KEY_B", KeyAction.DOWN, 0.0), KeyEvent("KEY_B", KeyAction.REPEAT, 0.3)])
    >>> keys.is_held("KEY_B")
    True
    >>> keys.apply([KeyEvent("", KeyAction.DEVICE_LOST, 0.4)])
    >>> keys.is_held("KEY_B"), keys.device_present
    (False, False)
    """

    def __init__(self) -> None:
        self._held: set[str] = set()
        self.device_present = True
        self.last_event_time: float | None = None

    def apply(self, events: Iterable[KeyEvent]) -> None:
        """Fold ``events`` (in reading order) into the held set."""
        for event in events:
            self._apply_one(event)

    def _apply_one(self, event: KeyEvent) -> None:
        self.last_event_time = event.time
        if event.action is KeyAction.DEVICE_LOST:
            self._held.clear()
            self.device_present = False
        elif event.action is KeyAction.DOWN:
            self._held.add(event.key)
            self.device_present = True      # a device that reports again is back
        elif event.action is KeyAction.UP:
            self._held.discard(event.key)
        # REPEAT: nothing to change; a held key stays held, a released one stays released

    def is_held(self, key: str) -> bool:
        """Whether ``key`` is held now."""
        return key in self._held

    def held(self) -> frozenset[str]:
        """Every key held now."""
        return frozenset(self._held)


__all__ = ["KeyAction", "KeyEvent", "HeldKeys"]
