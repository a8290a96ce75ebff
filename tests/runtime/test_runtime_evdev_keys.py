"""The evdev reading logic on a fake device: key-down/up/repeat, buffer overflow, a device that disappears;
and evdev imported only when a device is opened."""

from __future__ import annotations

import subprocess
import sys
from collections import namedtuple

import pytest

from scopepilot.runtime import HeldKeys, HoldToEnable, KeyAction
from scopepilot.runtime.evdev_keys import (EV_KEY, EV_SYN, MAX_EVENTS_PER_POLL, SYN_DROPPED, SYN_REPORT,
                                           EvdevKeyReader, evdev_key_name, open_evdev_keys)

Raw = namedtuple("Raw", "type code value")
NAMES = {30: "KEY_A", 48: "KEY_B", 46: "KEY_C"}
SYNC = Raw(EV_SYN, SYN_REPORT, 0)


class FakeDevice:
    """Hands out queued raw events, then ``None``; raises what it is told to; reports ``active`` keys."""

    def __init__(self, *queued):
        self.queued = list(queued)
        self.active: list[int] = []
        self.gone = False

    def read_one(self):
        if self.gone:
            raise OSError(19, "No such device")
        return self.queued.pop(0) if self.queued else None

    def active_keys(self):
        if self.gone:
            raise OSError(19, "No such device")
        return list(self.active)


def _reader(*queued) -> tuple[EvdevKeyReader, FakeDevice]:
    device = FakeDevice(*queued)
    return EvdevKeyReader(device, NAMES.__getitem__), device


def _actions(events):
    return [(e.key, e.action, e.time) for e in events]


def test_down_repeat_up_become_key_events_stamped_with_the_loop_clock():
    reader, device = _reader(Raw(EV_KEY, 48, 1), SYNC, Raw(EV_KEY, 48, 2), SYNC)
    assert _actions(reader.poll(7.0)) == [("KEY_B", KeyAction.DOWN, 7.0), ("KEY_B", KeyAction.REPEAT, 7.0)]
    assert reader.poll(7.002) == []
    device.queued += [Raw(EV_KEY, 48, 0), SYNC, Raw(2, 0, 5)]       # a relative axis (type 2) is ignored
    assert _actions(reader.poll(7.004)) == [("KEY_B", KeyAction.UP, 7.004)]


def test_a_pedal_read_through_the_reader_enables_while_held():
    reader, device = _reader(Raw(EV_KEY, 48, 1), SYNC)
    keys = HeldKeys()
    pedal = HoldToEnable(keys, "KEY_B")
    keys.apply(reader.poll(1.0))
    assert pedal.active(1.0)
    device.queued += [Raw(EV_KEY, 48, 0), SYNC]
    keys.apply(reader.poll(1.002))
    assert not pedal.active(1.002)


def test_a_device_that_disappears_yields_one_device_lost_and_releases_every_key():
    reader, device = _reader(Raw(EV_KEY, 48, 1), SYNC)
    keys = HeldKeys()
    keys.apply(reader.poll(1.0))
    device.gone = True
    events = reader.poll(1.002)
    assert _actions(events) == [("", KeyAction.DEVICE_LOST, 1.002)] and reader.lost
    keys.apply(events)
    assert not keys.is_held("KEY_B") and not keys.device_present
    assert reader.poll(1.004) == []


def test_after_a_buffer_overflow_the_resync_releases_keys_that_are_up_and_never_presses_one():
    reader, device = _reader(Raw(EV_KEY, 48, 1), Raw(EV_KEY, 30, 1), SYNC)
    keys = HeldKeys()
    keys.apply(reader.poll(1.0))
    # the kernel dropped events (KEY_B's release among them); what follows up to SYN_REPORT is unreliable
    device.queued += [Raw(EV_SYN, SYN_DROPPED, 0), Raw(EV_KEY, 46, 1), SYNC]
    device.active = [30, 46]                               # A still down, B released, C pressed meanwhile
    events = reader.poll(1.002)
    assert _actions(events) == [("KEY_B", KeyAction.UP, 1.002)]
    keys.apply(events)
    assert keys.held() == {"KEY_A"}


def test_a_flood_of_events_is_read_over_several_periods():
    flood = [Raw(EV_KEY, 48, 2)] * (MAX_EVENTS_PER_POLL + 10)
    reader, _ = _reader(Raw(EV_KEY, 48, 1), *flood)
    assert len(reader.poll(1.0)) == MAX_EVENTS_PER_POLL
    assert len(reader.poll(1.002)) == 11


def test_a_device_without_pending_events_that_raises_eagain_reads_as_empty():
    class Eagain(FakeDevice):
        def read_one(self):
            raise BlockingIOError(11, "Resource temporarily unavailable")

    reader = EvdevKeyReader(Eagain(), NAMES.__getitem__)
    assert reader.poll(1.0) == [] and not reader.lost


def test_key_names_come_from_evdev_codes_with_aliases_and_unnamed_codes():
    class Ecodes:
        EV_KEY = 1
        bytype = {1: {48: "KEY_B", 113: ["KEY_MIN_INTERESTING", "KEY_MUTE"]}}

    assert evdev_key_name(Ecodes, 48) == "KEY_B"
    assert evdev_key_name(Ecodes, 113) == "KEY_MIN_INTERESTING"
    assert evdev_key_name(Ecodes, 999) == "KEY_999"


def test_the_runtime_imports_without_evdev_and_opening_a_device_says_what_is_missing(monkeypatch):
    code = ("import sys; sys.modules['evdev'] = None; import scopepilot.runtime, scopepilot.runtime.evdev_keys; "
            "print('ok')")
    assert subprocess.run([sys.executable, "-c", code], capture_output=True, text=True).stdout.strip() == "ok"
    monkeypatch.setitem(sys.modules, "evdev", None)
    with pytest.raises(ImportError, match="pip install evdev"):
        open_evdev_keys("/dev/input/event-none")


def test_open_uses_evdev_and_grabs_the_device(monkeypatch):
    opened = []

    class FakeInputDevice(FakeDevice):
        def __init__(self, path):
            super().__init__(Raw(EV_KEY, 48, 1))
            self.grabbed = False
            opened.append((path, self))

        def grab(self):
            self.grabbed = True

    fake = type(sys)("evdev")
    fake.InputDevice = FakeInputDevice
    fake.ecodes = type("E", (), {"EV_KEY": 1, "bytype": {1: {48: "KEY_B"}}})
    monkeypatch.setitem(sys.modules, "evdev", fake)
    reader = open_evdev_keys("/dev/input/by-id/pedal-event-kbd")
    (path, device), = opened
    assert path == "/dev/input/by-id/pedal-event-kbd" and device.grabbed
    assert _actions(reader.poll(1.0)) == [("KEY_B", KeyAction.DOWN, 1.0)]
