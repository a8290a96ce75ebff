"""Key events from a Linux input device (a foot pedal that enumerates as a keyboard) via evdev.

The reading logic is separate from the device: :class:`EvdevKeyReader` takes any object
with evdev's ``read_one()`` and ``active_keys()`` (an :class:`evdev.InputDevice`, or a
fake in the tests) and a function naming key codes, and turns what it reads into
:class:`~scopepilot.runtime.keys.KeyEvent` objects. Only :func:`open_evdev_keys` touches
the ``evdev`` package, imported there and not at module import: it is a Linux-only
optional dependency, and no input device exists on the build machines.

Events are stamped with the control loop's clock at the moment they are read, not with
evdev's own timestamps: those are wall-clock (``CLOCK_REALTIME``) by default, which may
jump, and the supervisor compares every time on one monotonic clock.
"""

from __future__ import annotations

from typing import Any, Callable, Protocol

from scopepilot.runtime.keys import KeyAction, KeyEvent

# the kernel's input ABI (linux/input-event-codes.h): fixed numbers, so no evdev import is needed to read them
EV_SYN = 0
EV_KEY = 1
SYN_REPORT = 0
SYN_DROPPED = 3
_KEY_ACTIONS = {0: KeyAction.UP, 1: KeyAction.DOWN, 2: KeyAction.REPEAT}

MAX_EVENTS_PER_POLL = 256
"""A flood of events never stalls a control period: the rest are read at the next one."""


class KeyDevice(Protocol):
    """The part of :class:`evdev.InputDevice` the reader uses (opened non-blocking)."""

    def read_one(self) -> Any:
        """The next pending event (with ``type``, ``code``, ``value``), or ``None``; ``OSError`` when gone."""
        ...

    def active_keys(self) -> list[int]:
        """Codes of the keys the kernel holds as pressed now."""
        ...


class EvdevKeyReader:
    """Reads key events from one input device, once per control period.

    Parameters
    ----------
    device : KeyDevice
        An opened, non-blocking evdev device (or a fake with the same two methods).
    key_name : callable
        Maps an ``EV_KEY`` code to its name (``48 → "KEY_B"``).

    Notes
    -----
    - A device that disappears (``OSError`` on read: unplugged, permission lost) yields one
      :attr:`KeyAction.DEVICE_LOST` event and the reader stays lost; every key then reads
      as released.
    - When the kernel's buffer overflowed (``SYN_DROPPED``), the events up to the next
      ``SYN_REPORT`` are unreliable and skipped, and the reader resynchronises with
      ``active_keys()``. The resync only *releases* keys it had reported held and that are
      no longer down; it never presses one, so a lost key-up cannot leave a pedal stuck
      held and a lost key-down never enables motion.
    """

    def __init__(self, device: KeyDevice, key_name: Callable[[int], str]) -> None:
        self._device = device
        self._key_name = key_name
        self._down: set[str] = set()
        self._dropping = False
        self.lost = False

    def poll(self, now: float) -> list[KeyEvent]:
        """The key events pending now, stamped ``now`` (s, the loop's monotonic clock)."""
        if self.lost:
            return []
        events: list[KeyEvent] = []
        for _ in range(MAX_EVENTS_PER_POLL):
            try:
                raw = self._device.read_one()
            except BlockingIOError:     # nothing pending (a device opened without evdev's EAGAIN handling)
                break
            except OSError:
                return events + self._lose(now)
            if raw is None:
                break
            events += self._translate(raw, now)
        return events

    def _lose(self, now: float) -> list[KeyEvent]:
        self.lost = True
        self._down.clear()
        return [KeyEvent("", KeyAction.DEVICE_LOST, now)]

    def _translate(self, raw: Any, now: float) -> list[KeyEvent]:
        if raw.type == EV_SYN:
            return self._on_sync(raw.code, now)
        if raw.type != EV_KEY or self._dropping or raw.value not in _KEY_ACTIONS:
            return []
        name = self._key_name(raw.code)
        action = _KEY_ACTIONS[raw.value]
        if action is KeyAction.DOWN:
            self._down.add(name)
        elif action is KeyAction.UP:
            self._down.discard(name)
        return [KeyEvent(name, action, now)]

    def _on_sync(self, code: int, now: float) -> list[KeyEvent]:
        if code == SYN_DROPPED:
            self._dropping = True
            return []
        if code == SYN_REPORT and self._dropping:
            self._dropping = False
            return self._resync(now)
        return []

    def _resync(self, now: float) -> list[KeyEvent]:
        try:
            active = {self._key_name(code) for code in self._device.active_keys()}
        except OSError:
            return self._lose(now)
        released = sorted(self._down - active)
        self._down &= active
        return [KeyEvent(name, KeyAction.UP, now) for name in released]


def evdev_key_name(ecodes: Any, code: int) -> str:
    """The name evdev gives an ``EV_KEY`` code; the first of its aliases, ``KEY_<code>`` when unnamed."""
    name = ecodes.bytype[ecodes.EV_KEY].get(code)
    if isinstance(name, (list, tuple)):
        name = name[0]
    return name or f"KEY_{code}"


def open_evdev_keys(path: str, grab: bool = True) -> EvdevKeyReader:
    """Open the input device at ``path`` (``/dev/input/event5``, or a ``/dev/input/by-id/…`` link).

    Parameters
    ----------
    path : str
        The device node; a ``by-id`` link keeps naming the same pedal across reboots.
    grab : bool
        Take the device exclusively (``EVIOCGRAB``), so that pedal presses do not also type
        into whatever window has the focus.

    Raises
    ------
    ImportError
        When the ``evdev`` package is not installed (Linux only: ``pip install evdev``).
    OSError
        When the device cannot be opened (absent, or no permission: the user must be in
        the ``input`` group).
    """
    try:
        import evdev
    except ImportError as error:
        raise ImportError("reading a foot pedal or keyboard needs the 'evdev' package (Linux): "
                          "pip install evdev") from error
    device = evdev.InputDevice(path)
    if grab:
        device.grab()
    return EvdevKeyReader(device, lambda code: evdev_key_name(evdev.ecodes, code))


__all__ = ["EvdevKeyReader", "KeyDevice", "evdev_key_name", "open_evdev_keys", "MAX_EVENTS_PER_POLL"]
