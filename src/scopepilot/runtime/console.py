"""The local web console of the live runtime: a bridge the control loop meets once per period, and its web server.

Two halves, two threads:

- :class:`ConsoleBridge` is the thread-safe meeting point. The control loop *publishes*
  the supervisor's decision, a few metrics and the latest annotated frame, and *takes*
  the operator's commands (edges: each click arrives in one period only) and the console
  jog (a level, held while the page's jog button is pressed). The controlling page's
  heartbeat feeds a :class:`~scopepilot.runtime.operator_input.HeartbeatEnable`, so the
  console's enable lapses when the page stops beating (0.25 s by default).
- :class:`ConsoleServer` serves the page and a small JSON API (FastAPI on uvicorn, in a
  background thread), **on localhost only**, with **one controlling client at a time**:
  the first to claim control gets a token; commands and heartbeats without it are
  refused; everyone may watch the frame, the state and the metrics.

The console's *stop* is a software stop (``commands.stop``, → DISABLED): it asks this
program to stop commanding the arm. It is **not an emergency stop**; the arm's hardware
e-stop is.

Every time is on one monotonic clock (s), the loop's: the bridge stamps what arrives with
the ``clock`` it is given, so the tests drive it with an explicit clock.
"""

import hmac
import ipaddress
import math
import secrets
import socket
import threading
import time
from collections import deque
from dataclasses import asdict, dataclass
from importlib import resources
from typing import Any, Callable

import numpy as np
from pydantic import BaseModel

from scopepilot.runtime.jog import JogCommand
from scopepilot.runtime.operator_input import HeartbeatEnable
from scopepilot.runtime.supervisor import Decision, Event
from scopepilot.runtime.supervisor_inputs import OperatorCommands

COMMANDS = ("enable", "hold", "reset", "stop", "take_over", "hand_back")
"""The console's command edges: the fields of :class:`OperatorCommands` other than ``jog``."""

REMOVES_MOTION = frozenset({"stop", "hold", "take_over"})
"""Edges delivered however late they are taken: they only ever remove motion."""

LOCAL_NAMES = ("localhost", "127.0.0.1", "::1")
"""Host names the server answers to (its ``Host`` header), against DNS rebinding."""


@dataclass(frozen=True)
class ConsoleMetrics:
    """The figures the page shows; ``None`` (or NaN) where the loop has none.

    Parameters
    ----------
    tips_seen : int
        Tips detected in the newest frame.
    pixel_error_px : float or None
        Tracking point to image centre (px).
    insertion_m : float or None
        Insertion depth of the lens past the RCM (m).
    tissue_clearance_m : float or None
        Shortest lens-to-tissue distance (m).
    period_ms : float or None
        The control period, as measured recently (ms).
    period_p99_ms : float or None
        Its 99th percentile over the recent periods (ms).
    """

    tips_seen: int = 0
    pixel_error_px: float | None = None
    insertion_m: float | None = None
    tissue_clearance_m: float | None = None
    period_ms: float | None = None
    period_p99_ms: float | None = None

    def as_json(self) -> dict[str, float | int | None]:
        """The metrics as JSON values: a non-finite figure becomes ``null`` (JSON has no NaN)."""
        return {name: _finite(value) for name, value in asdict(self).items()}


def _finite(value: Any) -> Any:
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def _event_json(event: Event) -> dict[str, Any]:
    return {"time": event.time, "from": event.source.value, "to": event.target.value,
            "cause": event.cause.value, "also": [c.value for c in event.also]}


class ControlLease:
    """Who controls the console: one token at a time, lost when its heartbeat lapses.

    Not thread-safe by itself: :class:`ConsoleBridge` calls it under its lock.

    Parameters
    ----------
    timeout_s : float
        A controller with no heartbeat for this long (s) loses control; the claim counts
        as its first beat, so a page that never beats loses it too.
    """

    def __init__(self, timeout_s: float) -> None:
        self.timeout_s = timeout_s
        self.token: str | None = None
        self.last_beat = -math.inf
        self.seq = -1
        self.jog: JogCommand | None = None

    def live(self, now: float) -> bool:
        """Whether someone controls at ``now`` (a lapsed controller is dropped here)."""
        if self.token is not None and not now - self.last_beat < self.timeout_s:
            self.token, self.jog = None, None
        return self.token is not None

    def holds(self, token: str | None, now: float) -> bool:
        """Whether ``token`` is the live controller's."""
        return (token is not None and self.live(now)
                and hmac.compare_digest(token.encode(), self.token.encode()))

    def claim(self, now: float) -> str | None:
        """A fresh token, or ``None`` while another controller is live."""
        if self.live(now):
            return None
        self.token, self.last_beat, self.seq, self.jog = secrets.token_urlsafe(18), now, -1, None
        return self.token

    def beat(self, now: float, seq: int, jog: JogCommand | None) -> None:
        """Renew the lease; the jog of the newest beat wins (requests may overtake each other)."""
        self.last_beat = max(self.last_beat, now)
        if seq > self.seq:
            self.seq, self.jog = seq, jog

    def release(self) -> None:
        """Give up control at once."""
        self.token, self.jog = None, None

    def jog_at(self, now: float) -> JogCommand | None:
        """The jog held now: none once the lease lapsed, so a dead page never keeps the lens moving."""
        return self.jog if self.live(now) else None


class ConsoleBridge:
    """The thread-safe meeting point of the control loop and the console's web server.

    Parameters
    ----------
    enable : HeartbeatEnable or None
        The console's enable source, beaten by the controlling page's heartbeat: pass the
        loop's own (``OperatorInput.console``) so the ``EnableSet`` sees it. ``None``
        makes one with ``heartbeat_timeout_s``.
    clock : callable
        Monotonic seconds, the loop's clock (``time.monotonic``); stamps what arrives.
    heartbeat_timeout_s : float
        Only when ``enable`` is ``None``: its lapse (s).
    max_events : int
        How many of the supervisor's last events the page lists.

    Notes
    -----
    The loop calls :meth:`take_commands` and :meth:`publish` each period, and
    :meth:`publish_frame` when a new annotated frame exists; the server calls the rest.
    Every method holds the lock for a few microseconds only (a JPEG is encoded outside
    it), so the loop's period never waits on a request. Only the server's thread beats
    ``enable`` (under the lock); the loop reads ``enable.active(now)`` without it, which is
    safe because a beat is one float assignment and ``last_beat`` never returns to ``None``.

    Examples
    --------
    >>> clock = iter([0.0, 0.05, 0.1]).__next__
    >>> bridge = ConsoleBridge(clock=clock)
    >>> token = bridge.claim()                             # at 0.0
    >>> bridge.heartbeat(token, seq=1, jog=None)            # at 0.05
    True
    >>> bridge.command(token, "enable")                     # at 0.1
    True
    >>> bridge.take_commands(0.1).enable, bridge.take_commands(0.102).enable   # an edge
    (True, False)
    >>> bridge.enable.active(0.29), bridge.enable.active(0.30)
    (True, False)
    """

    def __init__(self, enable: HeartbeatEnable | None = None, clock: Callable[[], float] = time.monotonic,
                 heartbeat_timeout_s: float = 0.25, max_events: int = 20) -> None:
        self.enable = enable if enable is not None else HeartbeatEnable(heartbeat_timeout_s)
        self.clock = clock
        self._lock = threading.Lock()
        self._lease = ControlLease(self.enable.timeout_s)
        self._pending: dict[str, float] = {}
        self._status: dict[str, Any] | None = None
        self._published_at = -math.inf
        self._events: deque[dict[str, Any]] = deque(maxlen=max_events)
        self._frame: tuple[int, float, bytes | np.ndarray] | None = None

    @property
    def heartbeat_timeout_s(self) -> float:
        """The console enable's lapse, and the controller's lease (s)."""
        return self.enable.timeout_s

    # ------------------------------------------------------------------ the control loop's side
    def take_commands(self, now: float) -> OperatorCommands:
        """The commands that arrived since the last call (edges), and the console jog held at ``now``.

        Parameters
        ----------
        now : float
            This period's time (s, the bridge's clock).

        Returns
        -------
        OperatorCommands
            Each edge is true in one call only. An edge older than the heartbeat timeout
            is dropped (a loop that stalled must not act on an old click), except those
            that only remove motion (stop, hold, take over). ``jog`` is the controlling
            page's held jog, ``None`` once its heartbeat lapsed; merge it with the pedal's
            with :func:`~scopepilot.runtime.jog.agreed_jog`.
        """
        with self._lock:
            pending, self._pending = self._pending, {}
            jog = self._lease.jog_at(now)
        edges = {name: name in REMOVES_MOTION or now - t < self.heartbeat_timeout_s for name, t in pending.items()}
        return OperatorCommands(**edges, jog=jog)

    def publish(self, now: float, decision: Decision, metrics: ConsoleMetrics | None = None,
                inactive: tuple[str, ...] = ()) -> None:
        """Show this period's supervisor decision and metrics.

        Parameters
        ----------
        now : float
            This period's time (s).
        decision : Decision
            What the supervisor returned (state, mode, events).
        metrics : ConsoleMetrics or None
            The figures to show (the last ones stay when ``None``).
        inactive : tuple of str
            The required enable sources not active now (``EnableSet.inactive(now)``).
        """
        state = decision.state
        status = {"state": state.state.value, "mode": decision.mode.value, "cause": state.cause.value,
                  "since": state.since, "tracking_armed": state.tracking_armed, "inactive": list(inactive),
                  "jog": decision.jog.value if decision.jog else None, "time": now}
        with self._lock:
            previous = self._status or {}
            status["metrics"] = metrics.as_json() if metrics else previous.get("metrics", ConsoleMetrics().as_json())
            self._status, self._published_at = status, now
            self._events.extend(_event_json(e) for e in decision.events)

    def publish_frame(self, frame: bytes | np.ndarray, capture_time: float) -> None:
        """Show a new annotated frame: JPEG bytes, or a BGR image encoded when a page asks for it.

        An image is copied, so the loop may draw into its buffer again; it is encoded at
        most once, in the server's thread, never in the control period.
        """
        frame = bytes(frame) if isinstance(frame, (bytes, bytearray, memoryview)) else np.array(frame, copy=True)
        with self._lock:
            seq = self._frame[0] + 1 if self._frame else 1
            self._frame = (seq, capture_time, frame)

    # ------------------------------------------------------------------ the web server's side
    def claim(self) -> str | None:
        """Claim control: a token, or ``None`` while another client controls."""
        with self._lock:
            return self._lease.claim(self.clock())

    def release(self, token: str | None) -> bool:
        """Give up control (the console enable lapses ``heartbeat_timeout_s`` after the last beat)."""
        with self._lock:
            if not self._lease.holds(token, self.clock()):
                return False
            self._lease.release()
            return True

    def heartbeat(self, token: str | None, seq: int, jog: JogCommand | None) -> bool:
        """A heartbeat of the page, with the jog it holds; refused (``False``) unless from the controller."""
        with self._lock:
            now = self.clock()
            if not self._lease.holds(token, now):
                return False
            self._lease.beat(now, seq, jog)
            self.enable.beat(now)
            return True

    def command(self, token: str | None, name: str) -> bool:
        """Queue the edge ``name`` (one of :data:`COMMANDS`); refused (``False``) unless from the controller."""
        if name not in COMMANDS:
            raise ValueError(f"unknown console command '{name}'; one of {COMMANDS}")
        with self._lock:
            now = self.clock()
            if not self._lease.holds(token, now):
                return False
            self._pending.setdefault(name, now)   # two clicks in one period are one edge
            return True

    def snapshot(self) -> dict[str, Any]:
        """What every page polls: state, metrics, events, frame number, control and enable (JSON)."""
        with self._lock:
            now = self.clock()
            status = dict(self._status) if self._status else {"state": None, "metrics": ConsoleMetrics().as_json()}
            status.update(events=list(self._events), published_age_s=_finite(max(0.0, now - self._published_at)),
                          frame_seq=self._frame[0] if self._frame else 0, controlled=self._lease.live(now),
                          console_enable=self.enable.active(now), heartbeat_timeout_s=self.heartbeat_timeout_s)
        return status

    def latest_frame(self, quality: int = 80) -> tuple[int, float, bytes] | None:
        """The newest frame as ``(seq, capture_time, jpeg)``, or ``None`` before the first."""
        with self._lock:
            frame = self._frame
        if frame is None or isinstance(frame[2], bytes):
            return frame
        jpeg = _encode_jpeg(frame[2], quality)
        with self._lock:
            if self._frame is frame:     # cache it unless a newer frame arrived meanwhile
                self._frame = (frame[0], frame[1], jpeg)
        return frame[0], frame[1], jpeg


def _encode_jpeg(image: np.ndarray, quality: int) -> bytes:
    import cv2

    ok, buffer = cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, quality])
    if not ok:
        raise ValueError(f"could not encode a frame of shape {image.shape} as JPEG")
    return buffer.tobytes()


# ---------------------------------------------------------------------- the web server
class HeartbeatBody(BaseModel):
    """A heartbeat's body: the page's sequence number and the jog it holds (``None``: none)."""

    seq: int = 0
    jog: JogCommand | None = None


def check_localhost(host: str) -> str:
    """``host`` when it is a loopback address or ``localhost``; a ``ValueError`` naming the risk otherwise."""
    try:
        local = host == "localhost" or ipaddress.ip_address(host).is_loopback
    except ValueError:
        local = False
    if not local:
        raise ValueError(f"the console listens on localhost only (127.0.0.1, ::1 or localhost), not '{host}': "
                         "it commands a robot arm, so it must not be reachable from the network "
                         "(view it from another machine through an SSH tunnel)")
    return host


def _host_name(header: str) -> str:
    """The name of a ``Host`` header without its port (``[::1]:8000`` → ``::1``)."""
    if header.startswith("["):
        return header[1:].split("]", 1)[0]
    return header.rsplit(":", 1)[0] if header.count(":") == 1 else header


def page_html() -> str:
    """The console's page (``console_page.html`` beside this module)."""
    return resources.files("scopepilot.runtime").joinpath("console_page.html").read_text(encoding="utf-8")


def create_app(bridge: ConsoleBridge) -> Any:
    """The console's FastAPI application on ``bridge`` (see docs/runtime.md, "Web console", for the endpoints)."""
    from fastapi import FastAPI, Header, HTTPException, Request, Response
    from fastapi.responses import HTMLResponse, JSONResponse

    app = FastAPI(title="scopepilot console", docs_url=None, redoc_url=None, openapi_url=None)
    html = page_html()
    interval_s = min(0.1, bridge.heartbeat_timeout_s / 2.5)   # ≥ two beats per timeout: one lost beat is not a lapse
    not_controller = "not the controlling client: take control first (one controller at a time; others watch)"

    @app.middleware("http")
    async def local_host_only(request: Request, call_next):
        # a page on another site whose name resolves to 127.0.0.1 (DNS rebinding) sends its own Host
        if _host_name(request.headers.get("host", "")) not in LOCAL_NAMES:
            return JSONResponse({"detail": "the console answers to localhost names only"}, status_code=400)
        return await call_next(request)

    @app.get("/", response_class=HTMLResponse)
    async def page() -> HTMLResponse:
        return HTMLResponse(html, headers={"Cache-Control": "no-store"})

    @app.get("/api/state")
    async def state() -> JSONResponse:
        return JSONResponse(bridge.snapshot(), headers={"Cache-Control": "no-store"})

    @app.get("/api/frame.jpg")
    def frame(after: int = 0) -> Response:   # sync: a lazy JPEG encode runs in the thread pool
        latest = bridge.latest_frame()
        if latest is None or latest[0] <= after:
            return Response(status_code=204 if latest else 404, headers={"Cache-Control": "no-store"})
        seq, capture_time, jpeg = latest
        return Response(jpeg, media_type="image/jpeg", headers={
            "Cache-Control": "no-store", "X-Frame-Seq": str(seq), "X-Frame-Time": repr(capture_time)})

    @app.post("/api/control")
    async def claim() -> dict[str, Any]:
        token = bridge.claim()
        if token is None:
            raise HTTPException(409, "another client controls the console; you may watch")
        return {"token": token, "heartbeat_interval_s": interval_s, "heartbeat_timeout_s": bridge.heartbeat_timeout_s}

    @app.delete("/api/control")
    async def release(x_console_token: str | None = Header(None)) -> dict[str, bool]:
        if not bridge.release(x_console_token):
            raise HTTPException(403, not_controller)
        return {"released": True}

    @app.post("/api/heartbeat")
    async def heartbeat(body: HeartbeatBody | None = None,
                        x_console_token: str | None = Header(None)) -> dict[str, bool]:
        body = body or HeartbeatBody()
        if not bridge.heartbeat(x_console_token, body.seq, body.jog):
            raise HTTPException(403, not_controller)
        return {"ok": True}

    @app.post("/api/command/{name}")
    async def command(name: str, x_console_token: str | None = Header(None)) -> dict[str, str]:
        if name not in COMMANDS:
            raise HTTPException(404, f"unknown command '{name}'; one of {list(COMMANDS)}")
        if not bridge.command(x_console_token, name):
            raise HTTPException(403, not_controller)
        return {"queued": name}

    return app


def _bind(host: str, port: int) -> socket.socket:
    """A listening socket on ``host``, checked to be a loopback address once bound."""
    family, kind, proto, _, address = socket.getaddrinfo(host, port, type=socket.SOCK_STREAM)[0]
    sock = socket.socket(family, kind, proto)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)   # a restart on the same port is not refused
    sock.bind(address)
    bound = sock.getsockname()[0]
    if not ipaddress.ip_address(bound).is_loopback:   # a 'localhost' that a hosts file maps elsewhere
        sock.close()
        raise ValueError(f"'{host}' resolved to {bound}, not a loopback address: the console listens on localhost only")
    sock.listen(64)
    return sock


class ConsoleServer:
    """The console's web server (uvicorn in a background thread), on localhost only.

    Parameters
    ----------
    bridge : ConsoleBridge
        What the pages see and command.
    host : str
        A loopback address or ``localhost``; anything else raises ``ValueError`` here.
    port : int
        The port; 0 picks a free one (:meth:`start` returns it).

    Examples
    --------
    >>> ConsoleServer(ConsoleBridge(), host="0.0.0.0")
    Traceback (most recent call last):
    ...
    ValueError: the console listens on localhost only (127.0.0.1, ::1 or localhost), not '0.0.0.0': ...
    """

    def __init__(self, bridge: ConsoleBridge, host: str = "127.0.0.1", port: int = 0) -> None:
        self.bridge = bridge
        self.host = check_localhost(host)
        self.port = port
        self.app = create_app(bridge)
        self._server: Any = None
        self._thread: threading.Thread | None = None

    @property
    def url(self) -> str:
        """The page's address (after :meth:`start`)."""
        name = f"[{self.host}]" if ":" in self.host else self.host
        return f"http://{name}:{self.port}/"

    def start(self, timeout_s: float = 10.0) -> int:
        """Serve in a background thread; returns the bound port once the server accepts connections."""
        import uvicorn

        if self._thread is not None:
            raise RuntimeError("the console server is already running")
        sock = _bind(self.host, self.port)
        self.port = sock.getsockname()[1]
        config = uvicorn.Config(self.app, log_level="warning", access_log=False, lifespan="off", ws="none",
                                timeout_graceful_shutdown=1)
        self._server = uvicorn.Server(config)
        self._thread = threading.Thread(target=self._server.run, kwargs={"sockets": [sock]},
                                        name="scopepilot-console", daemon=True)
        self._thread.start()
        self._wait_started(sock, timeout_s)
        return self.port

    def _wait_started(self, sock: socket.socket, timeout_s: float) -> None:
        deadline = time.monotonic() + timeout_s
        while not self._server.started:
            if not self._thread.is_alive() or time.monotonic() > deadline:
                self.stop()
                sock.close()
                raise RuntimeError(f"the console server did not start on {self.host}:{self.port}")
            time.sleep(0.01)

    def stop(self, timeout_s: float = 5.0) -> None:
        """Stop serving and join the thread (open connections are closed)."""
        if self._thread is None:
            return
        self._server.should_exit = True
        self._thread.join(timeout_s)
        if self._thread.is_alive():
            self._server.force_exit = True
            self._thread.join(timeout_s)
        self._thread, self._server = None, None

    def __enter__(self) -> "ConsoleServer":
        self.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()


__all__ = ["COMMANDS", "REMOVES_MOTION", "ConsoleMetrics", "ControlLease", "ConsoleBridge", "HeartbeatBody",
           "check_localhost", "create_app", "page_html", "ConsoleServer"]
