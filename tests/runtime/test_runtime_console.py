"""The console's bridge and API on an explicit clock: one controller, heartbeat lapse, edges, frames, localhost."""

from __future__ import annotations

import math
import socket
import time
import warnings
from pathlib import Path

import cv2
import httpx
import numpy as np
import pytest

from scopepilot.runtime import (BackendStatus, Cause, Decision, JogCommand, MotionMode, OperatorCommands, State,
                                SupervisorConfig, SupervisorInputs, SupervisorState, initial_state, step)
from scopepilot.runtime.console import (COMMANDS, ConsoleBridge, ConsoleMetrics, ConsoleServer, check_localhost,
                                        create_app)

with warnings.catch_warnings():
    # Starlette ≥ 1.0 prefers httpx2 for its TestClient; the httpx it still supports is installed
    warnings.filterwarnings("ignore", message=".*install `httpx2`")
    from fastapi.testclient import TestClient

TIMEOUT = 0.25  # s, the console enable's lapse (OperatorInputConfig.heartbeat_timeout_s default)
DOC = Path(__file__).resolve().parents[2] / "docs" / "runtime.md"


class Clock:
    """A monotonic clock the test sets by hand (s)."""

    def __init__(self, t: float = 100.0) -> None:
        self.t = t

    def __call__(self) -> float:
        return self.t


@pytest.fixture
def clock() -> Clock:
    return Clock()


@pytest.fixture
def bridge(clock) -> ConsoleBridge:
    return ConsoleBridge(clock=clock, heartbeat_timeout_s=TIMEOUT)


def _client(bridge: ConsoleBridge) -> TestClient:
    return TestClient(create_app(bridge), base_url="http://127.0.0.1")


@pytest.fixture
def client(bridge) -> TestClient:
    return _client(bridge)


def _claim(client: TestClient) -> dict[str, str]:
    response = client.post("/api/control")
    assert response.status_code == 200, response.text
    return {"X-Console-Token": response.json()["token"]}


def _beat(client: TestClient, token: dict[str, str], seq: int = 0, jog: str | None = None) -> int:
    return client.post("/api/heartbeat", json={"seq": seq, "jog": jog}, headers=token).status_code


def _decision(state: State, events=()) -> Decision:
    mode = {State.ENABLED: MotionMode.HOLD, State.TRACKING: MotionMode.TRACK}.get(state, MotionMode.NONE)
    return Decision(SupervisorState(state, since=99.0, cause=Cause.STARTUP), mode, tuple(events))


# ------------------------------------------------------------------ one controller, others watch
def test_the_first_client_to_claim_controls_and_a_second_claim_is_refused_with_409(client):
    first = client.post("/api/control")
    assert first.status_code == 200 and first.json()["heartbeat_interval_s"] == pytest.approx(0.1)
    second = client.post("/api/control")
    assert second.status_code == 409 and "watch" in second.json()["detail"]
    assert client.get("/api/state").json()["controlled"] is True


@pytest.mark.parametrize("name", COMMANDS)
def test_a_watcher_commands_nothing(client, bridge, name):
    token = _claim(client)
    for refused in ({}, {"X-Console-Token": "not-the-token"}):
        assert client.post(f"/api/command/{name}", headers=refused).status_code == 403
        assert _beat(client, refused) == 403
        assert client.delete("/api/control", headers=refused).status_code == 403
    assert bridge.take_commands(bridge.clock()) == OperatorCommands()
    assert not bridge.enable.active(bridge.clock())            # a watcher's beat enables nothing
    assert client.post(f"/api/command/{name}", headers=token).status_code == 200


def test_watchers_see_the_page_the_state_and_the_frame(client, bridge):
    _claim(client)
    bridge.publish(bridge.clock(), _decision(State.HOLDING))
    bridge.publish_frame(b"\xff\xd8jpeg\xff\xd9", capture_time=bridge.clock())
    assert "scopepilot console" in client.get("/").text
    assert client.get("/api/state").json()["state"] == "HOLDING"
    assert client.get("/api/frame.jpg").status_code == 200


def test_the_controller_can_release_and_another_client_then_claims(client):
    token = _claim(client)
    assert client.delete("/api/control", headers=token).status_code == 200
    assert client.post("/api/command/enable", headers=token).status_code == 403   # the old token is dead
    assert client.get("/api/state").json()["controlled"] is False
    assert client.post("/api/control").status_code == 200


def test_an_unknown_command_is_404(client):
    assert client.post("/api/command/launch", headers=_claim(client)).status_code == 404


# ------------------------------------------------------------------ heartbeat and enable
def test_the_heartbeat_keeps_the_enable_until_250_ms_after_the_last_beat(client, bridge, clock):
    token = _claim(client)
    assert not bridge.enable.active(clock.t)                   # a claim alone is no consent
    for seq in range(1, 4):
        assert _beat(client, token, seq) == 200
        last = clock.t
        clock.t += 0.1
    assert bridge.enable.active(last + TIMEOUT - 0.001)
    assert client.get("/api/state").json()["console_enable"] is True
    assert not bridge.enable.active(last + TIMEOUT)
    clock.t = last + TIMEOUT
    assert client.get("/api/state").json()["console_enable"] is False


def test_a_controller_whose_heartbeat_lapsed_loses_control(client, bridge, clock):
    token = _claim(client)
    _beat(client, token, 1)
    clock.t += TIMEOUT
    assert client.post("/api/command/enable", headers=token).status_code == 403
    assert _beat(client, token, 2) == 403
    assert not bridge.enable.active(clock.t)                   # a late beat does not revive the enable
    assert client.get("/api/state").json()["controlled"] is False
    other = _claim(client)
    assert other != token and _beat(client, other, 1) == 200


def test_a_claim_never_followed_by_a_beat_lapses_too(client, clock):
    _claim(client)
    clock.t += TIMEOUT
    assert client.post("/api/control").status_code == 200


def test_the_bridge_feeds_the_loops_own_heartbeat_source(clock):
    from scopepilot.runtime import OperatorInput, OperatorInputConfig

    op = OperatorInput(OperatorInputConfig(required=("console",), heartbeat_timeout_s=TIMEOUT))
    bridge = ConsoleBridge(op.console, clock=clock)
    token = bridge.claim()
    assert bridge.heartbeat(token, seq=1, jog=None)
    assert op.enabled(clock.t + 0.2) and not op.enabled(clock.t + TIMEOUT)


# ------------------------------------------------------------------ commands are edges, jog a level
@pytest.mark.parametrize("name", COMMANDS)
def test_each_command_arrives_at_the_bridge_as_one_edge(client, bridge, clock, name):
    token = _claim(client)
    for _ in range(2):                                          # two clicks within one period: one edge
        assert client.post(f"/api/command/{name}", headers=token).json() == {"queued": name}
    first = bridge.take_commands(clock.t + 0.002)
    assert getattr(first, name) and sum(getattr(first, c) for c in COMMANDS) == 1
    assert bridge.take_commands(clock.t + 0.004) == OperatorCommands()


def test_an_edge_the_loop_takes_too_late_is_dropped_unless_it_only_removes_motion(client, bridge, clock):
    token = _claim(client)
    for name in COMMANDS:
        client.post(f"/api/command/{name}", headers=token)
    late = bridge.take_commands(clock.t + 1.0)                  # the loop stalled for a second
    assert (late.stop, late.hold, late.take_over) == (True, True, True)
    assert (late.enable, late.reset, late.hand_back) == (False, False, False)


def test_the_jog_is_held_while_the_beats_carry_it_and_lapses_with_them(client, bridge, clock):
    token = _claim(client)
    _beat(client, token, 1, "zoom_in")
    assert bridge.take_commands(clock.t).jog is JogCommand.ZOOM_IN
    assert bridge.take_commands(clock.t + 0.1).jog is JogCommand.ZOOM_IN      # a level, not an edge
    _beat(client, token, 3, None)
    _beat(client, token, 2, "pan_left")                         # overtaken by the release: ignored
    assert bridge.take_commands(clock.t).jog is None
    _beat(client, token, 4, "pan_up")
    assert bridge.take_commands(clock.t + TIMEOUT - 0.001).jog is JogCommand.PAN_UP
    assert bridge.take_commands(clock.t + TIMEOUT).jog is None                  # the page died mid-press
    assert _beat(client, token, 5, "sideways") == 422


# ------------------------------------------------------------------ live view and state
def test_the_frame_endpoint_serves_the_published_jpeg(client, bridge, clock):
    assert client.get("/api/frame.jpg").status_code == 404     # nothing published yet
    ok, jpeg = cv2.imencode(".jpg", np.full((48, 64, 3), 90, np.uint8))
    bridge.publish_frame(jpeg.tobytes(), capture_time=clock.t)
    response = client.get("/api/frame.jpg")
    assert response.status_code == 200 and response.headers["content-type"] == "image/jpeg"
    assert response.content == jpeg.tobytes() and response.headers["x-frame-seq"] == "1"
    assert client.get("/api/frame.jpg?after=1").status_code == 204   # nothing newer: no bytes resent


def test_an_image_is_copied_and_encoded_when_a_page_asks(client, bridge, clock):
    image = np.zeros((48, 64, 3), np.uint8)
    image[:, 32:] = 255
    bridge.publish_frame(image, capture_time=clock.t)
    image[:] = 0                                                # the loop draws its next frame into the buffer
    decoded = cv2.imdecode(np.frombuffer(client.get("/api/frame.jpg").content, np.uint8), cv2.IMREAD_COLOR)
    assert decoded.shape == (48, 64, 3) and decoded[:, 40:].mean() > 200 and decoded[:, :24].mean() < 50
    assert client.get("/api/state").json()["frame_seq"] == 1


def test_the_state_endpoint_shows_the_supervisors_decision_and_the_metrics(client, bridge, clock):
    inputs = SupervisorInputs(enabled=True, frame_age_s=0.01, tips_age_s=0.01, perception_error=False,
                              backend=BackendStatus.healthy(), watchdog_missed=False, rcm_alarm=False,
                              commands=OperatorCommands(enable=True))
    decision = step(inputs, initial_state(clock.t), SupervisorConfig(), clock.t)
    bridge.publish(clock.t, decision, ConsoleMetrics(tips_seen=2, pixel_error_px=math.nan, insertion_m=0.08),
                   inactive=("pedal",))
    state = client.get("/api/state").json()
    assert (state["state"], state["mode"], state["inactive"]) == ("ENABLED", "hold", ["pedal"])
    assert state["events"] == [{"time": clock.t, "from": "DISABLED", "to": "ENABLED", "cause": "enable", "also": []}]
    assert state["metrics"]["tips_seen"] == 2 and state["metrics"]["pixel_error_px"] is None   # NaN → null
    clock.t += 3.0
    assert client.get("/api/state").json()["published_age_s"] == pytest.approx(3.0)          # the page greys out


def test_the_page_says_its_stop_is_a_software_stop_and_so_do_the_docs(client):
    page = client.get("/").text
    assert "software stop, not an emergency stop" in page and "e-stop" in page
    doc = DOC.read_text(encoding="utf-8")
    assert "## Web console" in doc, "docs/runtime.md has no Web console section"
    console_section = doc.split("## Web console", 1)[1]
    assert "software stop" in console_section and "not an e-stop" in console_section


# ------------------------------------------------------------------ localhost only
@pytest.mark.parametrize("host", ["0.0.0.0", "::", "192.168.1.20", "10.0.0.5", "scope-cart.local", ""])
def test_a_host_other_than_localhost_is_refused(bridge, host):
    with pytest.raises(ValueError, match="localhost only"):
        ConsoleServer(bridge, host=host)


@pytest.mark.parametrize("host", ["127.0.0.1", "localhost", "::1", "127.0.0.2"])
def test_loopback_hosts_are_accepted(host):
    assert check_localhost(host) == host


def test_a_request_naming_another_host_is_refused(client):
    # DNS rebinding: a foreign site whose name resolves to 127.0.0.1 sends its own Host header
    assert client.get("/api/state", headers={"host": "attacker.example:8000"}).status_code == 400
    assert client.get("/api/state", headers={"host": "localhost:8000"}).status_code == 200


def test_the_server_starts_on_a_free_localhost_port_and_stops_cleanly():
    server = ConsoleServer(ConsoleBridge(clock=time.monotonic))
    port = server.start()
    try:
        assert port > 0 and server.url == f"http://127.0.0.1:{port}/"
        assert httpx.get(server.url + "api/state", timeout=5).json()["state"] is None
        assert httpx.post(server.url + "api/control", timeout=5).status_code == 200
    finally:
        server.stop()
    with pytest.raises(OSError), socket.create_connection(("127.0.0.1", port), timeout=1):
        pass
    assert server.start() == port                                # the same port again after a clean stop
    server.stop()
