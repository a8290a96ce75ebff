"""Enable sources with injected key events and explicit times: hold-to-enable, heartbeat, the required set, jog keys."""

from __future__ import annotations

import math

import pytest

from scopepilot.config import unitless_float_fields
from scopepilot.runtime import (DEFAULT_JOG_KEYS, EnableSet, EnableSource, HeartbeatEnable, HeldKeys, HoldToEnable,
                                JogCommand, KeyAction, KeyEvent, OperatorInput, OperatorInputConfig, agreed_jog,
                                jog_command)
from scopepilot.runtime.jog import JOG_DIRECTIONS

DOWN, UP, REPEAT, LOST = KeyAction.DOWN, KeyAction.UP, KeyAction.REPEAT, KeyAction.DEVICE_LOST


def _pedal(*events: tuple[str, KeyAction, float]) -> HoldToEnable:
    keys = HeldKeys()
    keys.apply(KeyEvent(*e) for e in events)
    return HoldToEnable(keys, "KEY_B")


# ------------------------------------------------------------------ hold-to-enable
def test_hold_to_enable_is_active_between_key_down_and_key_up():
    pedal = _pedal()
    assert not pedal.active(0.0)
    pedal.keys.apply([KeyEvent("KEY_B", DOWN, 1.0)])
    assert pedal.active(1.0) and pedal.active(50.0)     # no timeout: evdev reports the release
    pedal.keys.apply([KeyEvent("KEY_B", UP, 51.0)])
    assert not pedal.active(51.0)


def test_key_repeats_keep_it_held_but_never_press_a_released_key():
    pedal = _pedal(("KEY_B", DOWN, 1.0), ("KEY_B", REPEAT, 1.25), ("KEY_B", REPEAT, 1.28))
    assert pedal.active(1.3)
    pedal.keys.apply([KeyEvent("KEY_B", UP, 1.4), KeyEvent("KEY_B", REPEAT, 1.41)])
    assert not pedal.active(1.41)


def test_other_keys_do_not_enable():
    assert not _pedal(("KEY_A", DOWN, 1.0), ("KEY_C", DOWN, 1.0)).active(1.0)


def test_a_device_that_disappears_reads_as_released_until_a_fresh_press():
    pedal = _pedal(("KEY_B", DOWN, 1.0), ("", LOST, 2.0))
    assert not pedal.active(2.0) and not pedal.keys.device_present
    pedal.keys.apply([KeyEvent("KEY_B", REPEAT, 2.1)])
    assert not pedal.active(2.1)
    pedal.keys.apply([KeyEvent("KEY_B", DOWN, 3.0)])
    assert pedal.active(3.0) and pedal.keys.device_present


# ------------------------------------------------------------------ heartbeat
def test_the_heartbeat_source_lapses_timeout_after_the_last_beat():
    console = HeartbeatEnable(timeout_s=0.25)
    assert not console.active(0.0)                       # no heartbeat yet
    for t in (1.0, 1.1, 1.2):
        console.beat(t)
    assert console.active(1.2) and console.active(1.449)
    assert not console.active(1.45) and not console.active(math.nan)
    console.beat(1.1)                                    # a late, older beat does not revive it
    assert not console.active(1.46)
    console.beat(1.5)
    assert console.active(1.5)


@pytest.mark.parametrize("timeout", [0.0, -0.1, math.nan])
def test_a_heartbeat_timeout_must_be_positive(timeout):
    with pytest.raises(ValueError):
        HeartbeatEnable(timeout)


# ------------------------------------------------------------------ the required set
def test_motion_needs_every_required_source_and_ignores_the_others():
    pedal = _pedal(("KEY_B", DOWN, 1.0))
    console = HeartbeatEnable(0.25)
    both = EnableSet({"pedal": pedal, "console": console}, required=["pedal", "console"])
    pedal_only = EnableSet({"pedal": pedal, "console": console}, required=["pedal"])
    assert not both.active(1.0) and both.inactive(1.0) == ("console",)
    assert pedal_only.active(1.0)
    console.beat(1.0)
    assert both.active(1.1) and both.inactive(1.1) == ()
    assert not both.active(1.3)                          # the console lapsed: the set lapses with it
    assert isinstance(pedal, EnableSource) and isinstance(console, EnableSource) and isinstance(both, EnableSource)


def test_a_set_requires_at_least_one_known_source():
    with pytest.raises(ValueError, match="at least one"):
        EnableSet({"console": HeartbeatEnable(0.25)}, required=[])
    with pytest.raises(ValueError, match="pedal"):
        EnableSet({"console": HeartbeatEnable(0.25)}, required=["pedal"])


# ------------------------------------------------------------------ configuration and the whole input
def test_operator_input_wires_the_configured_sources():
    op = OperatorInput(OperatorInputConfig(required=("pedal", "console"), heartbeat_timeout_s=0.25))
    op.keys.apply([KeyEvent("KEY_B", DOWN, 1.0)])
    assert not op.enabled(1.0)
    op.console.beat(1.0)
    assert op.enabled(1.2) and not op.enabled(1.25)


@pytest.mark.parametrize("bad", [dict(required=()), dict(required=("foot",)), dict(heartbeat_timeout_s=0.0),
                                 dict(heartbeat_timeout_s=math.inf), dict(heartbeat_timeout_s=True),
                                 dict(enable_key="b"), dict(enable_key="KEY_C"), dict(jog_keys={"x": "zoom_in"}),
                                 dict(jog_keys={"KEY_X": "spin"}), dict(pedal=1)])
def test_operator_input_config_refuses_mistakes(bad):
    with pytest.raises(ValueError):
        OperatorInputConfig(**bad)


def test_operator_input_config_defaults_and_units():
    config = OperatorInputConfig()
    assert (config.required, config.heartbeat_timeout_s, config.enable_key) == (("pedal",), 0.25, "KEY_B")
    assert config.jog_keys == DEFAULT_JOG_KEYS
    assert unitless_float_fields(OperatorInputConfig) == []


# ------------------------------------------------------------------ jog keys
def test_the_default_map_covers_every_jog_and_the_pedal_zooms():
    assert set(DEFAULT_JOG_KEYS.values()) == set(JogCommand)
    assert (DEFAULT_JOG_KEYS["KEY_C"], DEFAULT_JOG_KEYS["KEY_A"]) == (JogCommand.ZOOM_IN, JogCommand.ZOOM_OUT)
    assert "KEY_B" not in DEFAULT_JOG_KEYS


def test_jog_directions_are_opposite_in_pairs_and_unit():
    for a, b in [(JogCommand.ZOOM_IN, JogCommand.ZOOM_OUT), (JogCommand.PAN_LEFT, JogCommand.PAN_RIGHT),
                 (JogCommand.PAN_UP, JogCommand.PAN_DOWN)]:
        assert [x + y for x, y in zip(JOG_DIRECTIONS[a], JOG_DIRECTIONS[b])] == [0.0, 0.0, 0.0]
        assert sum(v * v for v in JOG_DIRECTIONS[a]) == 1.0
    assert JOG_DIRECTIONS[JogCommand.ZOOM_IN] == (0.0, 0.0, 1.0)     # along the optical axis, into the cavity


def test_held_keys_give_one_jog_and_conflicts_give_none():
    op = OperatorInput(OperatorInputConfig())
    assert op.jog() is None
    op.keys.apply([KeyEvent("KEY_B", DOWN, 1.0), KeyEvent("KEY_UP", DOWN, 1.0)])
    assert op.jog() is JogCommand.PAN_UP
    op.keys.apply([KeyEvent("KEY_UP", REPEAT, 1.3)])
    assert op.jog() is JogCommand.PAN_UP
    op.keys.apply([KeyEvent("KEY_DOWN", DOWN, 1.4)])
    assert op.jog() is None                              # up and down at once: nobody chose a direction
    op.keys.apply([KeyEvent("KEY_UP", UP, 1.5)])
    assert op.jog() is JogCommand.PAN_DOWN
    op.keys.apply([KeyEvent("", LOST, 1.6)])
    assert op.jog() is None and not op.enabled(1.6)


def test_two_keys_for_the_same_jog_agree_and_a_custom_map_applies():
    assert jog_command({"KEY_C", "KEY_PAGEUP"}) is JogCommand.ZOOM_IN
    assert jog_command({"KEY_F1"}, {"KEY_F1": JogCommand.PAN_LEFT}) is JogCommand.PAN_LEFT
    assert jog_command({"KEY_C"}, {"KEY_F1": JogCommand.PAN_LEFT}) is None


def test_pedal_and_console_jogs_must_agree():
    assert agreed_jog() is None and agreed_jog(None, None) is None
    assert agreed_jog(JogCommand.ZOOM_IN, JogCommand.ZOOM_IN) is JogCommand.ZOOM_IN
    assert agreed_jog(JogCommand.ZOOM_IN, JogCommand.ZOOM_OUT) is None
