"""The UR controller emulator: its wire format and arm alone, then ur-rtde's real clients against it.

Every test that talks to an emulator starts its own, in its own process, on a free loopback
address (ur_emulator_kit), and stops it; every wait is bounded.
"""

from __future__ import annotations

import time

import numpy as np
import pytest
from typer.testing import CliRunner

import ur_emulator_kit as kit
from scopepilot.emulators.ur import rtde_codec as rc
from scopepilot.emulators.ur.arm import EmulatedArm
from scopepilot.robot.ur3e import UR3e

rtde_control = pytest.importorskip("rtde_control")
rtde_receive = pytest.importorskip("rtde_receive")
dashboard_client = pytest.importorskip("dashboard_client")


# ---------------------------------------------------------------- no network
def test_rtde_packages_round_trip_big_endian():
    types = ["DOUBLE", "VECTOR6D", "INT32", "UINT32", "BOOL"]
    values = [12.5, [0.1, -0.2, 0.3, 0.0, 1.0, -1.0], -7, 3, True]
    payload = rc.pack_values(types, values)
    assert len(payload) == 8 + 48 + 4 + 4 + 1
    assert payload[:8] == bytes.fromhex("4029000000000000")  # 12.5, big-endian IEEE 754
    assert rc.unpack_values(types, payload) == values
    pkg = rc.pack_package(rc.START)
    assert pkg == b"\x00\x03S"
    assert rc.variable_type("input_int_register_0", inputs=True) == "INT32"
    assert rc.variable_type("output_int_register_0", inputs=True) == "NOT_FOUND"  # not writable
    assert rc.variable_type("input_double_register_48") == "NOT_FOUND"  # 0…47 only


def test_an_output_recipe_packs_sampled_outputs_live_registers_and_zeros_for_the_rest():
    from scopepilot.emulators.ur.control_script import Registers
    from scopepilot.emulators.ur.rtde_server import _OutputRecipe

    names = ["timestamp", "actual_q", "output_int_register_2", "output_double_register_5",
             "output_bit_register_64", "actual_current"]
    types = [rc.variable_type(n) for n in names]
    regs = Registers()
    recipe = _OutputRecipe(names, types, regs, sampled={"timestamp", "actual_q"})
    sample = {"timestamp": 1.25, "actual_q": [0.1, 0.2, 0.3, 0.4, 0.5, 0.6]}
    regs.output_int[2], regs.output_double[5] = 7, -3.5  # registers are read when packed, not at set-up
    assert rc.unpack_values(types, recipe.pack(sample)) == [1.25, sample["actual_q"], 7, -3.5, False, [0.0] * 6]
    regs.output_int[2] = 2
    assert rc.unpack_values(types, recipe.pack(sample))[2] == 2


def test_a_client_that_stops_reading_never_blocks_the_sender_and_loses_nothing_in_order():
    import socket

    from scopepilot.emulators.ur.links import Client, Link

    listener = socket.create_server(("127.0.0.1", 0))
    peer = socket.create_connection(listener.getsockname())
    server, _ = listener.accept()
    listener.close()
    link = Link()
    client = Client(server, link, "test")
    try:
        message = bytes(range(256)) * 64  # 16 KiB: the socket buffers fill within a few dozen
        t0 = time.perf_counter()
        for k in range(200):  # 3.2 MiB while the peer reads nothing
            client.send(bytes([k]) + message)
        assert time.perf_counter() - t0 < 1.0  # the controller's cycle is not held by a stalled client
        link.reply_delay_s = 0.01  # slow replies go through the sender thread, after what is queued
        client.send(b"last")
        received = bytearray()
        peer.settimeout(5.0)
        expected = 200 * (1 + len(message)) + 4
        while len(received) < expected:
            received += peer.recv(1 << 16)
        for k in range(200):
            chunk = received[k * (1 + len(message)):(k + 1) * (1 + len(message))]
            assert chunk[0] == k and chunk[1:] == message
        assert bytes(received[-4:]) == b"last"
    finally:
        client.close()
        peer.close()


def test_the_emulated_arm_obeys_the_latency_and_the_acceleration():
    arm = EmulatedArm(UR3e(), UR3e().home, period_s=0.002, latency_periods=2)
    arm.speedj(np.array([0.2, -0.1, 0, 0, 0, 0]), acceleration=2.0)  # 0.2 rad/s at 2 rad/s²: 0.1 s ramp
    speeds = []
    for _ in range(80):
        arm.step()
        speeds.append(arm.qd.copy())
    speeds = np.array(speeds)
    assert np.all(speeds[:2] == 0.0)  # two periods of latency
    # the leading joint ramps at exactly a·dt per period, the other in proportion (they arrive together)
    np.testing.assert_allclose(speeds[2:10, 0], 0.004 * np.arange(1, 9), atol=1e-12)
    np.testing.assert_allclose(speeds[2:10, 1], -0.002 * np.arange(1, 9), atol=1e-12)
    np.testing.assert_allclose(speeds[60], [0.2, -0.1, 0, 0, 0, 0], atol=1e-12)  # held once reached
    arm.halt()
    arm.step()
    assert not arm.moving


# ---------------------------------------------------------------- the real clients
def test_ur_rtde_connects_uploads_its_script_and_streams_speedj():
    q0 = kit.iv_d_start()
    with kit.emulator(q0=q0) as emu:
        r = rtde_receive.RTDEReceiveInterface(emu.host, 500.0)
        c = rtde_control.RTDEControlInterface(emu.host, 500.0)
        try:
            assert c.isProgramRunning() and emu.state()["program_running"]
            np.testing.assert_allclose(r.getActualQ(), q0, atol=1e-12)
            t0 = r.getTimestamp()
            time.sleep(0.1)
            assert 0.08 < r.getTimestamp() - t0 < 0.5  # the controller clock advances (500 Hz packages)
            for _ in range(150):  # 0.3 s of speedJ at 500 Hz
                t = c.initPeriod()
                assert c.speedJ([0.0, 0.0, 0.0, 0.0, 0.0, 0.2], 4.0, 0.002)
                c.waitPeriod(t)
            assert abs(r.getActualQd()[5] - 0.2) < 1e-9  # reached at 4 rad/s² in 50 ms
            assert emu.state()["commands"].get(9, 0) >= 100  # the script ran the speedJ commands
            assert c.isJointsWithinSafetyLimits(list(q0))
            assert not c.isJointsWithinSafetyLimits([7.0, 0, 0, 0, 0, 0])  # beyond ±2π
            assert c.speedStop(10.0)
            assert kit.wait_for(lambda: max(abs(v) for v in r.getActualQd()) == 0.0, 1.0)
            c.stopScript()
            assert kit.wait_for(lambda: not emu.state()["program_running"], 2.0)
            assert "stopScript" in emu.state()["program_stopped_by"]
        finally:
            c.disconnect()
            r.disconnect()


def test_the_rtde_watchdog_stops_the_script_and_the_arm_when_no_update_arrives():
    with kit.emulator() as emu:
        c = rtde_control.RTDEControlInterface(emu.host, 500.0)
        r = rtde_receive.RTDEReceiveInterface(emu.host, 500.0)
        try:
            assert c.setWatchdog(50.0)  # 20 ms
            for _ in range(100):
                t = c.initPeriod()
                c.speedJ([0.3, 0, 0, 0, 0, 0], 10.0, 0.002)
                c.waitPeriod(t)
            assert r.getActualQd()[0] == pytest.approx(0.3)
            t_last = time.monotonic()  # the client "dies": no command, no kick
            assert kit.wait_for(lambda: not emu.state()["program_running"], 1.0)
            s = emu.state()
            assert "watchdog" in s["program_stopped_by"]
            assert time.monotonic() - t_last < 0.5
            assert kit.wait_for(lambda: not np.any(emu.state()["qd"]), 0.5)  # ramped down at 10 rad/s²: 30 ms
            # kicks alone keep it alive
            assert c.reuploadScript() and kit.wait_for(c.isProgramRunning, 5.0)
            assert c.setWatchdog(50.0)
            for _ in range(150):
                t = c.initPeriod()
                assert c.kickWatchdog()
                c.waitPeriod(t)
            assert emu.state()["program_running"]
        finally:
            c.disconnect()
            r.disconnect()


def test_the_dashboard_answers_as_polyscope_and_refuses_an_early_unlock():
    with kit.emulator(unlock_delay_s=0.3) as emu:
        d = dashboard_client.DashboardClient(emu.host)
        d.connect(2000)
        try:
            assert d.polyscopeVersion().startswith("5.")
            assert d.isInRemoteControl() and not d.running()
            emu.fault("protective_stop")
            assert "PROTECTIVE_STOP" in d.safetystatus()
            with pytest.raises(Exception, match="Cannot unlock protective stop until 5s"):
                d.unlockProtectiveStop()
            time.sleep(0.35)
            d.closeSafetyPopup()
            d.unlockProtectiveStop()
            assert "NORMAL" in d.safetystatus() and not emu.state()["protective_stop"]
        finally:
            d.disconnect()


def test_two_emulators_run_side_by_side_on_their_own_addresses():
    q_a, q_b = kit.iv_d_start(), UR3e().home
    with kit.emulator(q0=q_a) as a, kit.emulator(q0=q_b) as b:
        assert a.host != b.host
        ra, rb = rtde_receive.RTDEReceiveInterface(a.host, 500.0), rtde_receive.RTDEReceiveInterface(b.host, 500.0)
        try:
            np.testing.assert_allclose(ra.getActualQ(), q_a, atol=1e-12)
            np.testing.assert_allclose(rb.getActualQ(), q_b, atol=1e-12)
        finally:
            ra.disconnect()
            rb.disconnect()


def test_the_emulate_command_refuses_a_non_loopback_address_in_one_line():
    import scopepilot.cli.emulate_ur  # noqa: F401
    from scopepilot.cli import app

    res = CliRunner().invoke(app, ["emulate", "ur", "--host", "192.168.1.5"])
    assert res.exit_code == 2
    assert "--host: the emulator binds a loopback address" in " ".join(res.output.split())
    res = CliRunner().invoke(app, ["emulate", "ur", "--robot", "ur5"])
    assert res.exit_code == 2 and "--robot: choose one of ['ur3', 'ur3e']" in " ".join(res.output.split())


@pytest.mark.parametrize("command, option, text, says", [
    ("ur", "--joints-deg", "1,2,x,4,5,6", "six numbers in degrees separated by commas"),
    ("ur", "--joints-deg", "1,2,3", "six finite angles in degrees"),
    ("mycobot", "--angles", "0,0,nan,0,0,0", "six finite angles in degrees (J1…J6)"),
])
def test_the_emulate_commands_refuse_bad_start_angles_in_one_line(command, option, text, says):
    import scopepilot.cli.emulate_mycobot  # noqa: F401
    import scopepilot.cli.emulate_ur  # noqa: F401
    from scopepilot.cli import app

    res = CliRunner().invoke(app, ["emulate", command, option, text])
    assert res.exit_code == 2 and f"{option}: {says}, got {text!r}" in " ".join(res.output.split())
