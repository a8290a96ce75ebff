"""The web console in a real headless browser: Debian's chromium and chromium-driver driven by Selenium.

The page is loaded from a running :class:`ConsoleServer`; a small loop thread stands in
for the control loop (a real :class:`Supervisor`, the bridge's commands and enable). The
browser and its driver are Debian's, named explicitly: Selenium Manager is never asked
(it would download a driver), and Chromium resolves no host name but the server's.
Missing browser or driver fails the test: ``make test`` installs them.
"""

from __future__ import annotations

import math
import os
import threading
import time
from pathlib import Path

import cv2
import numpy as np
import pytest

from scopepilot.runtime import (BackendStatus, Cause, Decision, JogCommand, MotionMode, OperatorCommands, State,
                                Supervisor, SupervisorConfig, SupervisorInputs, SupervisorState)
from scopepilot.runtime.console import ConsoleBridge, ConsoleMetrics, ConsoleServer

CHROMIUM = Path("/usr/bin/chromium")
CHROMEDRIVER = Path("/usr/bin/chromedriver")
INSTALL = "`make test` installs them (apt-get install chromium chromium-driver)"
TIMEOUT = 0.25     # s, the console enable's lapse
BEAT = 0.1         # s, the page's heartbeat interval
POLL = 0.01        # s, the stand-in loop's period and this test's sampling
WAIT = 10.0        # s, for the page to show what the bridge holds (a loaded 2-core machine)
CHROMIUM_FLAGS = [
    "--headless=new", "--no-sandbox",                       # the tests run as root
    "--disable-dev-shm-usage", "--disable-gpu", "--window-size=1360,980", "--hide-scrollbars",
    # no network: no update, sync, field trials or prefetch; every name but localhost fails to resolve
    "--no-first-run", "--no-default-browser-check", "--disable-background-networking", "--disable-sync",
    "--disable-component-update", "--disable-default-apps", "--disable-extensions", "--disable-breakpad",
    "--disable-domain-reliability", "--disable-client-side-phishing-detection", "--metrics-recording-only",
    "--disable-features=Translate,OptimizationHints,MediaRouter,AutofillServerCommunication",
    "--host-resolver-rules=MAP * ~NOTFOUND, EXCLUDE localhost, EXCLUDE 127.0.0.1",
]


def _require_browser() -> None:
    missing = [str(p) for p in (CHROMIUM, CHROMEDRIVER) if not os.access(p, os.X_OK)]
    if missing:
        pytest.fail(f"the console's browser test needs Debian's chromium and chromium-driver; missing {missing}: "
                    f"{INSTALL}", pytrace=False)
    try:
        import selenium  # noqa: F401
    except ImportError:
        pytest.fail("the console's browser test needs selenium: `make test` installs the test extra", pytrace=False)


@pytest.fixture
def browser(monkeypatch, tmp_path):
    _require_browser()
    from selenium import webdriver
    from selenium.webdriver.chrome.options import Options
    from selenium.webdriver.chrome.service import Service

    # were Selenium Manager ever run, it would fail here instead of downloading a driver
    monkeypatch.setenv("SE_MANAGER_PATH", "/bin/false")
    monkeypatch.setenv("SE_OFFLINE", "true")
    options = Options()
    options.binary_location = str(CHROMIUM)
    for flag in CHROMIUM_FLAGS + [f"--user-data-dir={tmp_path / 'profile'}"]:
        options.add_argument(flag)
    driver = webdriver.Chrome(service=Service(executable_path=str(CHROMEDRIVER)), options=options)
    driver.set_page_load_timeout(30)
    yield driver
    driver.quit()


def _annotated_frame() -> bytes:
    """A stand-in for the loop's annotated endoscope frame: tissue, two tips, the r and R circles."""
    image = np.zeros((480, 640, 3), np.uint8)
    image[:] = (40, 50, 120)
    cv2.circle(image, (320, 240), 90, (255, 255, 255), 1)
    cv2.circle(image, (320, 240), 180, (0, 200, 255), 1)
    for tip in ((250, 200), (400, 290)):
        cv2.circle(image, tip, 8, (0, 255, 0), -1)
    cv2.drawMarker(image, (325, 245), (255, 0, 255), cv2.MARKER_CROSS, 24, 2)
    cv2.putText(image, "IV-D  t=12.30 s", (12, 28), cv2.FONT_HERSHEY_SIMPLEX, 0.8, (255, 255, 255), 2)
    return cv2.imencode(".jpg", image)[1].tobytes()


class StandInLoop(threading.Thread):
    """The control loop's use of the bridge each period: take commands, step the supervisor, publish.

    Records every period's commands, so the test sees the edges and the jog the loop received.
    """

    def __init__(self, bridge: ConsoleBridge) -> None:
        super().__init__(daemon=True)
        self.bridge = bridge
        self.halt = threading.Event()
        self.received: list[tuple[float, OperatorCommands]] = []
        self.supervisor = Supervisor(SupervisorConfig(), time.monotonic())

    def period(self, now: float) -> None:
        commands = self.bridge.take_commands(now)
        self.received.append((now, commands))
        decision = self.supervisor.update(SupervisorInputs(
            enabled=self.bridge.enable.active(now), frame_age_s=0.01, tips_age_s=math.inf,
            perception_error=False, backend=BackendStatus.healthy(), watchdog_missed=False, rcm_alarm=False,
            commands=commands), now)
        self.bridge.publish(now, decision, ConsoleMetrics(tips_seen=2, pixel_error_px=14.2, insertion_m=0.083,
                                                          tissue_clearance_m=0.031, period_ms=10.0,
                                                          period_p99_ms=10.6))

    def run(self) -> None:
        while not self.halt.is_set():
            self.period(time.monotonic())
            time.sleep(POLL)

    def edges(self, name: str) -> int:
        return sum(getattr(c, name) for _, c in list(self.received))

    def jogs(self) -> list[JogCommand | None]:
        return [c.jog for _, c in list(self.received)]


def _publish(bridge: ConsoleBridge, state: State) -> None:
    bridge.publish(time.monotonic(), Decision(SupervisorState(state, time.monotonic(), Cause.STARTUP),
                                              MotionMode.NONE, ()))


def _text(browser, element_id: str) -> str:
    from selenium.webdriver.common.by import By

    return browser.find_element(By.ID, element_id).text


def _wait(browser, condition, message: str, timeout: float = WAIT) -> None:
    from selenium.webdriver.support.ui import WebDriverWait

    WebDriverWait(browser, timeout, poll_frequency=POLL).until(lambda _: condition(), message)


def _until(condition, timeout: float) -> float | None:
    """The monotonic time at which ``condition()`` first held, or ``None`` after ``timeout`` (s)."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if condition():
            return time.monotonic()
        time.sleep(POLL / 2)
    return None


def test_the_page_follows_the_state_enables_with_its_heartbeat_and_lapses_when_it_stops(browser, tmp_path):
    from selenium.webdriver.common.action_chains import ActionChains
    from selenium.webdriver.common.by import By

    bridge = ConsoleBridge(clock=time.monotonic, heartbeat_timeout_s=TIMEOUT)
    bridge.publish_frame(_annotated_frame(), time.monotonic())
    _publish(bridge, State.DISABLED)
    with ConsoleServer(bridge) as server:
        browser.get(server.url)
        button = lambda name: browser.find_element(By.ID, name)   # noqa: E731

        # the state text follows the bridge's state
        _wait(browser, lambda: _text(browser, "state") == "DISABLED", "the page never showed DISABLED")
        _publish(bridge, State.FAULT)
        _wait(browser, lambda: _text(browser, "state") == "FAULT", "the page did not follow the bridge to FAULT")
        assert "s-FAULT" in button("state").get_attribute("class")
        _wait(browser, lambda: _text(browser, "frameinfo") == "frame 1", "the live view never showed the frame")
        assert not button("enable").is_enabled()                 # a watcher until it takes control

        loop = StandInLoop(bridge)
        loop.start()
        try:
            _wait(browser, lambda: _text(browser, "state") == "DISABLED", "the loop's state never reached the page")
            button("claim").click()
            _wait(browser, lambda: button("enable").is_enabled(), "taking control did not unlock the commands")
            _wait(browser, lambda: bridge.enable.active(time.monotonic()), "the page's heartbeat never arrived")

            # enable: one edge reaches the loop, and the supervisor enables
            button("enable").click()
            _wait(browser, lambda: loop.edges("enable") == 1, "the enable click never reached the loop")
            _wait(browser, lambda: _text(browser, "state") == "ENABLED", "the page never showed ENABLED")
            assert loop.supervisor.state.state is State.ENABLED

            # the heartbeat keeps the enable alive
            samples = []
            end = time.monotonic() + 1.0
            while time.monotonic() < end:
                samples.append(bridge.enable.active(time.monotonic()))
                time.sleep(POLL)
            assert all(samples), f"the enable lapsed {samples.count(False)} times in 1 s while the page beat"
            assert loop.edges("enable") == 1                     # an edge, not a level

            # a jog acts while its button is pressed, and stops when it is released
            ActionChains(browser).click_and_hold(button("zoom_in")).perform()
            _wait(browser, lambda: loop.jogs()[-1] is JogCommand.ZOOM_IN, "the held jog never reached the loop")
            _wait(browser, lambda: "mode jog" in _text(browser, "stateinfo"), "the page never showed the jog")
            ActionChains(browser).release().perform()
            _wait(browser, lambda: loop.jogs()[-1] is None, "releasing the jog button did not stop the jog", 1.0)
            browser.save_screenshot(str(tmp_path / "console.png"))

            # the page's heartbeat stops: the enable lapses within the timeout and one beat
            stopped = time.monotonic()
            browser.get("about:blank")
            lapsed = _until(lambda: not bridge.enable.active(time.monotonic()), 2.0)
            assert lapsed is not None, "the enable did not lapse after the page went away"
            assert bridge.enable.last_beat > stopped - BEAT - 0.1   # it was beating until the page went away
            assert lapsed - stopped <= TIMEOUT + BEAT + 0.15, f"lapsed {lapsed - stopped:.3f} s after the page left"
            _wait(browser, lambda: loop.supervisor.state.state is State.DISABLED, "the lapse did not disable", 1.0)
            assert loop.supervisor.state.cause is Cause.ENABLE_LAPSED
            assert bridge.claim() is not None                    # the dead page lost control
        finally:
            loop.halt.set()
            loop.join(2.0)
