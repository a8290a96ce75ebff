"""Enable sources behind one interface, the set of required ones, and the operator's input as a whole.

Motion needs a human's continuous consent. Each *enable source* answers one question,
``active(now)``:

- :class:`HoldToEnable`: a key held down, on a foot pedal that enumerates as a keyboard
  or on a keyboard (key-down/key-up events, :mod:`scopepilot.runtime.evdev_keys`);
- :class:`HeartbeatEnable`: the web console's enable, alive while the page's heartbeat
  keeps arriving (it lapses after ``heartbeat_timeout_s``, 0.25 s by default);
- :class:`EnableSet`: the sources the setup names as *required*; it is active only while
  every one of them is.

The supervisor takes ``EnableSet.active(now)`` each period: a lapse stops motion in that
period. Sources never read a clock themselves; every time is passed in, on the control
loop's monotonic clock, so the tests drive them with explicit times.
"""

from __future__ import annotations

from typing import Iterable, Literal, Mapping, Protocol, runtime_checkable

from pydantic import Field, field_validator, model_validator

from scopepilot.config import ConfigModel, Seconds
from scopepilot.runtime.jog import DEFAULT_JOG_KEYS, JogCommand, jog_command
from scopepilot.runtime.keys import HeldKeys

SourceName = Literal["pedal", "console"]


@runtime_checkable
class EnableSource(Protocol):
    """Anything that can say whether it consents to motion now."""

    def active(self, now: float) -> bool:
        """Whether this source enables motion at time ``now`` (s, the loop's monotonic clock)."""
        ...


class HoldToEnable:
    """Active while one key is held (a dead-man's pedal).

    Parameters
    ----------
    keys : HeldKeys
        The held keys of the device the key is on, fed by the loop once per period.
    key : str
        The enabling key's evdev name (``"KEY_B"``: the middle pedal of a three-pedal switch).

    Notes
    -----
    A key-repeat keeps it held, a key-up or a device that disappears releases it, and only
    a fresh key-down presses it again (:class:`~scopepilot.runtime.keys.HeldKeys`).
    """

    def __init__(self, keys: HeldKeys, key: str) -> None:
        self.keys = keys
        self.key = key

    def active(self, now: float) -> bool:
        """Whether the key is held now."""
        return self.keys.is_held(self.key)


class HeartbeatEnable:
    """Active while heartbeats keep arriving: the web console's enable.

    Parameters
    ----------
    timeout_s : float
        The source lapses once no heartbeat has arrived for this long (s).

    Examples
    --------
    >>> console = HeartbeatEnable(timeout_s=0.25)
    >>> console.beat(10.0)
    >>> console.active(10.2), console.active(10.25)
    (True, False)
    """

    def __init__(self, timeout_s: float) -> None:
        if not timeout_s > 0:
            raise ValueError(f"timeout_s must be positive, got {timeout_s}")
        self.timeout_s = timeout_s
        self.last_beat: float | None = None

    def beat(self, time: float) -> None:
        """Record a heartbeat that arrived at ``time`` (s); an older, late-delivered one changes nothing."""
        if self.last_beat is None or time > self.last_beat:
            self.last_beat = time

    def active(self, now: float) -> bool:
        """Whether the last heartbeat arrived less than ``timeout_s`` before ``now``."""
        # written so that a NaN time reads as lapsed
        return self.last_beat is not None and now - self.last_beat < self.timeout_s


class EnableSet:
    """The enable sources of a setup, and which of them motion requires.

    Parameters
    ----------
    sources : mapping of str to EnableSource
        Every source the setup has, by name.
    required : iterable of str
        The names motion needs active, at least one.

    Raises
    ------
    ValueError
        When ``required`` is empty (motion with no consent at all) or names an unknown source.
    """

    def __init__(self, sources: Mapping[str, EnableSource], required: Iterable[str]) -> None:
        self.sources = dict(sources)
        self.required = tuple(dict.fromkeys(required))
        if not self.required:
            raise ValueError("at least one enable source must be required: motion needs someone's consent")
        unknown = [name for name in self.required if name not in self.sources]
        if unknown:
            raise ValueError(f"required enable sources {unknown} are not among the setup's sources "
                             f"{sorted(self.sources)}")

    def active(self, now: float) -> bool:
        """Whether every required source is active at ``now`` (s)."""
        return all(self.sources[name].active(now) for name in self.required)

    def inactive(self, now: float) -> tuple[str, ...]:
        """The required sources that are not active at ``now``: what the console shows as missing."""
        return tuple(name for name in self.required if not self.sources[name].active(now))


class OperatorInputConfig(ConfigModel):
    """The operator's inputs in a setup file.

    Parameters
    ----------
    required : list of {"pedal", "console"}
        The enable sources motion needs, every one active.
    heartbeat_timeout_s : float
        The console's enable lapses after this long without a heartbeat (s).
    enable_key : str
        The hold-to-enable key (evdev name) on the pedal or keyboard.
    jog_keys : dict of str to JogCommand
        Key → jog; the default is :data:`~scopepilot.runtime.jog.DEFAULT_JOG_KEYS`.
    device : str or None
        The pedal's input device (``/dev/input/by-id/…-event-kbd``); ``None`` for none.
    """

    required: tuple[SourceName, ...] = Field(("pedal",), min_length=1,
                                             description="enable sources that must all be active for motion")
    heartbeat_timeout_s: Seconds = Field(0.25, gt=0, le=5.0, description="console enable lapses after (s)")
    enable_key: str = Field("KEY_B", description="hold-to-enable key (evdev name)")
    jog_keys: dict[str, JogCommand] = Field(default_factory=lambda: dict(DEFAULT_JOG_KEYS),
                                            description="key → jog command")
    device: str | None = Field(None, description="the pedal's /dev/input device, or none")

    @field_validator("enable_key")
    @classmethod
    def _evdev_name(cls, key: str) -> str:
        if not key.startswith(("KEY_", "BTN_")):
            raise ValueError(f"'{key}' is not an evdev key name (KEY_… or BTN_…)")
        return key

    @model_validator(mode="after")
    def _enable_key_is_not_a_jog_key(self) -> "OperatorInputConfig":
        # one pedal both enabling and jogging would move the lens the moment consent is given
        if self.enable_key in self.jog_keys:
            raise ValueError(f"jog_keys: {self.enable_key} is the enable_key; a key cannot also jog")
        bad = [k for k in self.jog_keys if not k.startswith(("KEY_", "BTN_"))]
        if bad:
            raise ValueError(f"jog_keys: {bad} are not evdev key names (KEY_… or BTN_…)")
        return self


class OperatorInput:
    """The operator's inputs together: held keys, the pedal and console sources, the required set, jog keys.

    Parameters
    ----------
    config : OperatorInputConfig
        Which sources are required, the keys, the heartbeat timeout.

    Notes
    -----
    Once per control period the loop feeds what arrived (``keys.apply(reader.poll(now))``,
    ``console.beat(t)`` for each heartbeat), then reads :meth:`enabled` and :meth:`jog`
    for the supervisor's inputs.

    Examples
    --------
    >>> from scopepilot.runtime.keys import KeyAction, KeyEvent
    >>> op = OperatorInput(OperatorInputConfig(required=("pedal",)))
    >>> op.keys.apply([KeyEvent("KEY_B", KeyAction.DOWN, 1.0), KeyEvent("KEY_C", KeyAction.DOWN, 1.0)])
    >>> op.enabled(1.0), op.jog().value
    (True, 'zoom_in')
    """

    def __init__(self, config: OperatorInputConfig) -> None:
        self.config = config
        self.keys = HeldKeys()
        self.pedal = HoldToEnable(self.keys, config.enable_key)
        self.console = HeartbeatEnable(config.heartbeat_timeout_s)
        self.enables = EnableSet({"pedal": self.pedal, "console": self.console}, config.required)

    def enabled(self, now: float) -> bool:
        """Whether every required source is active at ``now`` (s)."""
        return self.enables.active(now)

    def jog(self) -> JogCommand | None:
        """The jog the held keys ask for (``None``: none, or conflicting keys)."""
        return jog_command(self.keys.held(), self.config.jog_keys)


__all__ = ["EnableSource", "HoldToEnable", "HeartbeatEnable", "EnableSet", "OperatorInputConfig", "OperatorInput",
           "SourceName"]
