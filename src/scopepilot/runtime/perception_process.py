"""Perception in its own process: camera → detector → tips, always on the newest frame.

The control loop must keep its period (2 ms at 500 Hz) while a detector takes 20 ms a
frame and holds a core; in one process it would also contend for the GIL. So the camera
and perception run in a worker process (``spawn``: no GL context or ONNX thread pool is
inherited half-made), and the loop only reads what it produced:

- in the worker, a **capture thread** keeps the newest frame with its capture time (the
  loop's monotonic clock): an OpenCV device or URL read as fast as it delivers; a video
  file or image folder *played at its frame rate* (frame k is due at ``t_0 + k / fps``); or
  the **digital twin**, the scope's view rendered at ``fps`` from the arm's newest measured
  lens pose (the loop writes it into shared memory every period) with the scenario's
  instruments at the run's time;
- the worker's main thread takes the newest frame (older ones not yet perceived are
  dropped and counted), perceives it, carries the tips between frames
  (:mod:`scopepilot.vision.tip_tracks`), copies the frame into a slot of a shared-memory
  ring and sends a small :class:`TipResult` through a pipe;
- the loop's :meth:`PerceptionProcess.latest` drains the pipe without blocking and returns
  the newest result (``None`` when nothing new): a period never waits on perception.

A detector exception becomes a result with ``error`` set (the supervisor holds tracking);
a dead worker is seen by :meth:`PerceptionProcess.alive`. Tests inject a camera's faults
into the worker (:meth:`PerceptionProcess.inject`: stall, drop, latency, detector).
"""

from __future__ import annotations

import math
import multiprocessing as mp
import threading
import time
import traceback
from dataclasses import dataclass, field
from multiprocessing import shared_memory
from typing import Any

import numpy as np

from scopepilot.camera.pinhole import PinholeCamera

#: frames the shared ring holds: the worker writes one slot while the loop may read another
SLOTS = 3


@dataclass(frozen=True)
class PerceptionSpec:
    """What the worker builds (picklable: it crosses into the spawned process).

    Parameters
    ----------
    kind : {"digital-twin", "device", "url", "video", "images"}
    source : str or int
        Device index, URL, file or folder (unused for the twin).
    camera : PinholeCamera
        The intrinsics (px); frames of another size are refused.
    fps : float or None
        Rate of an image folder, of a source that reports none, and of the twin (Hz).
    perception : {"detector", "mask"}
    model : str or None
        ONNX file of the detector; the shipped one when None.
    tracks : dict
        :class:`~scopepilot.vision.tip_tracks.TipTrackConfig` fields.
    scenario : Scenario or None
        The twin's scenario: its instruments (tips and priorities) and tissue.
    t_zero : float
        The loop's clock reading at scenario time 0 (s); :meth:`PerceptionProcess.set_time_zero` moves it.
    threads : int
        ONNX Runtime intra-op threads.
    match_px : float
        Twin: a perceived tip takes the priority of the true tip within this distance (px).
    loop_video : bool
        Video or folder: start again at its end instead of stopping.
    nice : int
        How much lower than the control process the worker runs (``os.nice``): when the
        cores are short, the control period preempts perception, never the other way round.
    realtime_priority : int or None
        Run the worker under ``SCHED_FIFO`` at this priority (below the control thread's), so
        that the machine's other work does not delay the frames (:mod:`scopepilot.runtime.realtime`);
        ``nice`` then does not apply. Refused (needs root or ``CAP_SYS_NICE``): the normal scheduler.
    """

    kind: str
    source: Any
    camera: PinholeCamera
    fps: float | None = None
    perception: str = "detector"
    model: str | None = None
    tracks: dict = field(default_factory=dict)
    scenario: Any = None
    t_zero: float = 0.0
    threads: int = 1
    match_px: float = 75.0
    loop_video: bool = False
    #: a video file or image folder holds its first frame until the loop's time zero
    #: (:meth:`PerceptionProcess.set_time_zero`), so no frame plays out before the loop runs
    start_at_time_zero: bool = False
    nice: int = 5
    realtime_priority: int | None = None


@dataclass(frozen=True)
class TipResult:
    """One perceived frame, as the worker sends it (px, s).

    Attributes
    ----------
    seq : int
        Results sent before this one.
    frame : int
        Index of the camera frame (frames dropped in between are not perceived).
    capture_time : float
        When the frame was taken (s, the loop's clock).
    uv, confidence : ndarrays
        The tips the controller sees (found, then held), (K, 2) px and (K,).
    priority : ndarray or None
        Their class priorities (the twin: the instruments'), ``None`` when folded into the
        confidence (a camera: the Eq. 14 weight confidence × class weight).
    detected : int
        Tips found in this frame (the first ones); the rest are held.
    error : str or None
        Perception failed on this frame (the tips are then empty).
    slot : int
        The shared-memory slot holding the frame (−1: none).
    perceive_s : float
        Perception's compute time for this frame (s).
    frames_captured, frames_dropped : int
        Camera frames so far, and those never perceived (a newer one came first).
    """

    seq: int
    frame: int
    capture_time: float
    uv: np.ndarray
    confidence: np.ndarray
    priority: np.ndarray | None
    detected: int
    error: str | None = None
    slot: int = -1
    perceive_s: float = 0.0
    frames_captured: int = 0
    frames_dropped: int = 0


class PerceptionError(RuntimeError):
    """The perception process could not start (a model, a camera, the renderer); the message says why."""


# ------------------------------------------------------------------ the control process's side
class PerceptionProcess:
    """The worker process and the loop's view of it (see the module docstring).

    Parameters
    ----------
    spec : PerceptionSpec
    start_timeout_s : float
        How long :meth:`start` waits for the worker to load its model and open its camera.
    """

    def __init__(self, spec: PerceptionSpec, start_timeout_s: float = 120.0) -> None:
        self.spec = spec
        self.start_timeout_s = start_timeout_s
        cam = spec.camera
        self.shape = (cam.height, cam.width, 3)
        size = SLOTS * int(np.prod(self.shape)) + 8 * SLOTS
        self._shm = shared_memory.SharedMemory(create=True, size=size)
        self._frames, self._stamps = _views(self._shm, self.shape)
        self._stamps[:] = -1
        ctx = mp.get_context("spawn")
        self._pose = ctx.Array("d", 19)  # [sequence, t, scenario time zero, base_T_cam (16, row major)]
        self._pose[2] = math.nan if spec.start_at_time_zero else spec.t_zero
        self._conn, child = ctx.Pipe(duplex=True)
        self._stop = ctx.Event()
        self._proc = ctx.Process(target=_worker, args=(spec, child, self._pose, self._shm.name, self._stop),
                                 name="scopepilot-perception", daemon=True)
        self._pose_seq = 0
        self.last: TipResult | None = None

    # -------------------------------------------------------------- life
    def start(self) -> "PerceptionProcess":
        """Start the worker and wait until it reports ready (model loaded, camera open)."""
        try:
            self._proc.start()
            deadline = time.monotonic() + self.start_timeout_s
            while time.monotonic() < deadline:
                if self._conn.poll(0.05):
                    msg = self._conn.recv()
                    if msg == "ready":
                        return self
                    if isinstance(msg, tuple) and msg[0] == "failed":
                        raise PerceptionError(msg[1])
                elif not self._proc.is_alive():
                    raise PerceptionError("the perception process died while starting "
                                          f"(exit code {self._proc.exitcode})")
            raise PerceptionError(f"the perception process did not start within {self.start_timeout_s:g} s")
        except PerceptionError:
            self.stop()
            raise
        except BaseException as exc:  # a broken pipe, Ctrl-C: nothing left behind
            self.stop()
            if isinstance(exc, Exception):
                raise PerceptionError(f"the perception process could not start: {type(exc).__name__}: {exc}") from exc
            raise

    def stop(self) -> None:
        """Stop the worker and free the shared memory (idempotent)."""
        self._stop.set()
        if self._proc.pid is not None and self._proc.is_alive():
            self._proc.join(5.0)
            if self._proc.is_alive():
                self._proc.terminate()
                self._proc.join(2.0)
        self._conn.close()
        try:
            self._shm.close()
            self._shm.unlink()
        except (FileNotFoundError, BufferError):
            pass

    def __enter__(self) -> "PerceptionProcess":
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()

    def alive(self) -> bool:
        return self._proc.is_alive()

    @property
    def pid(self) -> int | None:
        return self._proc.pid

    # -------------------------------------------------------------- each period
    def latest(self) -> TipResult | None:
        """The newest result sent since the last call, or ``None``; never blocks."""
        newest = None
        try:
            while self._conn.poll():
                msg = self._conn.recv()
                if isinstance(msg, TipResult):
                    newest = msg
        except (EOFError, OSError):  # the worker is gone: alive() says so
            return None
        if newest is not None:
            self.last = newest
        return newest

    def frame(self, result: TipResult) -> np.ndarray | None:
        """A copy of the frame of ``result``, or ``None`` when its slot was overwritten since."""
        if result.slot < 0 or self._stamps[result.slot] != result.seq:
            return None
        image = self._frames[result.slot].copy()
        return image if self._stamps[result.slot] == result.seq else None

    def set_pose(self, t: float, base_T_cam: np.ndarray) -> None:
        """Publish the measured lens pose (base frame) at ``t`` (s): the twin renders from the newest."""
        self._pose_seq += 1
        with self._pose.get_lock():
            self._pose[0] = self._pose_seq
            self._pose[1] = t
            self._pose[3:19] = np.asarray(base_T_cam, float).reshape(16).tolist()

    def set_time_zero(self, t_zero: float) -> None:
        """The loop's clock reading at its time 0 (s): the twin's instruments start then, and a clip
        made with ``start_at_time_zero`` starts playing."""
        with self._pose.get_lock():
            self._pose[2] = t_zero

    def inject(self, fault: str, value: float = 1.0) -> None:
        """Inject a camera fault into the worker: ``stall`` (1 on, 0 off), ``drop`` (n frames),
        ``latency`` (extra s before each result; 0 off), ``detector`` (raise on n frames)."""
        if fault not in ("stall", "drop", "latency", "detector"):
            raise ValueError(f"unknown fault {fault!r}; choose stall, drop, latency or detector")
        self._conn.send(("fault", fault, float(value)))


def _views(shm: shared_memory.SharedMemory, shape: tuple[int, int, int]) -> tuple[np.ndarray, np.ndarray]:
    n = int(np.prod(shape))
    frames = np.ndarray((SLOTS, *shape), dtype=np.uint8, buffer=shm.buf[:SLOTS * n])
    stamps = np.ndarray((SLOTS,), dtype=np.int64, buffer=shm.buf[SLOTS * n:SLOTS * n + 8 * SLOTS])
    return frames, stamps


# ------------------------------------------------------------------ the worker
class _Newest:
    """The newest captured frame, handed from the capture thread to the perceiving one."""

    def __init__(self) -> None:
        self.cond = threading.Condition()
        self.item = None  # (index, capture_time, image, extra)
        self.captured = 0
        self.dropped = 0
        self.taken = -1
        self.error: str | None = None
        self.done = False

    def put(self, index: int, t: float, image: np.ndarray, extra=None) -> None:
        with self.cond:
            if self.item is not None and self.item[0] > self.taken:
                self.dropped += 1  # never perceived: a newer frame came first
            self.item = (index, t, image, extra)
            self.captured += 1
            self.cond.notify()

    def take(self, timeout: float):
        with self.cond:
            if self.item is None or self.item[0] <= self.taken:
                self.cond.wait(timeout)
            if self.item is None or self.item[0] <= self.taken:
                return None
            self.taken = self.item[0]
            return self.item


class _Faults:
    def __init__(self) -> None:
        self.stall = False
        self.drop = 0
        self.latency = 0.0
        self.detector = 0


def _capture_stream(spec: PerceptionSpec, newest: _Newest, stop, faults: _Faults, pose) -> None:
    """OpenCV device, URL, video file or image folder; a file or folder plays at its frame rate,
    from the loop's time zero with ``spec.start_at_time_zero``."""
    import cv2

    from scopepilot.vision.sources import folder_images

    paced = spec.kind in ("video", "images")
    files = folder_images(spec.source) if spec.kind == "images" else None
    cap = None if files is not None else cv2.VideoCapture(spec.source)
    if cap is not None and not cap.isOpened():
        newest.error = f"camera source {spec.source!r} could not be opened"
        newest.done = True
        return
    fps = spec.fps
    if cap is not None:
        reported = cap.get(cv2.CAP_PROP_FPS)
        fps = reported if (reported and math.isfinite(reported) and reported > 0 and spec.kind == "video") else fps
    fps = fps or 30.0
    while paced and spec.start_at_time_zero and math.isnan(pose[2]) and not stop.is_set():
        time.sleep(0.002)  # the loop has not started: the clip waits for it
    t0 = time.monotonic()
    k = 0
    try:
        while not stop.is_set():
            if paced:  # the file's own rate: frame k is due at t0 + k/fps
                due = t0 + k / fps
                wait = due - time.monotonic()
                if wait > 0:
                    time.sleep(wait)
            if files is not None:
                if k >= len(files):
                    if not spec.loop_video:
                        break
                    t0, k = time.monotonic(), 0
                    continue
                image = cv2.imread(str(files[k]), cv2.IMREAD_COLOR)
                ok = image is not None
            else:
                ok, image = cap.read()
                if not ok and spec.loop_video and spec.kind == "video":
                    cap.set(cv2.CAP_PROP_POS_FRAMES, 0)
                    t0, k = time.monotonic(), 0
                    continue
                if not ok:
                    break
            t = time.monotonic()
            if ok and not faults.stall:
                newest.put(k, t, image)
            k += 1
    finally:
        if cap is not None:
            cap.release()
        newest.done = True


def _capture_twin(spec: PerceptionSpec, newest: _Newest, stop, faults: _Faults, pose, ready: threading.Event) -> None:
    """The digital twin: the view from the newest measured lens pose, rendered at ``fps``."""
    try:
        from scopepilot.calibration.distortion import distort_frame
        from scopepilot.render.optics import OpticsConfig, apply_optics
        from scopepilot.render.renderer import EndoscopeRenderer
        from scopepilot.render.scene import EndoscopeScene
        from scopepilot.runtime.sources import InstrumentTips
        from scopepilot.sim.vision_loop import LOOP_SCENE

        scenario = spec.scenario
        tips = InstrumentTips(scenario.instruments)
        scene = EndoscopeScene(scenario, LOOP_SCENE)
        renderer = EndoscopeRenderer(scene, spec.camera)
    except Exception as exc:  # noqa: BLE001  reported by start()
        newest.error = f"digital twin: {type(exc).__name__}: {exc}"
        newest.done = True
        ready.set()
        return
    ready.set()
    optics = OpticsConfig(specular=False)
    rng = np.random.default_rng(0)
    segmentation = spec.perception == "mask"
    period = 1.0 / (spec.fps or 30.0)
    t0 = time.monotonic()
    k = 0
    try:
        with renderer:
            while not stop.is_set():
                wait = t0 + k * period - time.monotonic()
                if wait > 0:
                    time.sleep(wait)
                elif wait < -period:  # rendering fell behind: the camera's clock skips, it does not queue
                    k = math.floor((time.monotonic() - t0) / period)
                k += 1
                with pose.get_lock():
                    seq = pose[0]
                    t_zero = pose[2]
                    T = np.array(pose[3:19]).reshape(4, 4)
                if seq == 0 or faults.stall:
                    continue
                t = time.monotonic()
                world = tips.at(t - t_zero)
                scene.pose(T, world, t - t_zero)
                frame = renderer.render(segmentation=segmentation)
                image = apply_optics(frame.bgr, frame.depth, optics, rng, camera=spec.camera,
                                     tissue=frame.instrument < 0 if frame.has_segmentation else None)
                if image is not frame.bgr:
                    frame = type(frame)(image, frame.depth, frame.instrument, frame.tip_region, frame.geom)
                frame = distort_frame(frame, spec.camera)  # a distorted camera file: the twin shows that lens
                cam_p = (world - T[:3, 3]) @ T[:3, :3]
                newest.put(k, t, frame, spec.camera.project(cam_p))
    finally:
        newest.done = True


def _perceiver(spec: PerceptionSpec):
    """``perceive(item) → (uv, confidence, priority_or_None)`` before tracking, and whether priority is truth-matched."""
    if spec.kind == "digital-twin":
        from scopepilot.sim.vision_loop import make_perception

        perception = make_perception(spec.perception, spec.model)

        from scopepilot.calibration.distortion import undistort_tips

        def perceive(image):
            p = perception(image)
            # tips found in the (possibly distorted) twin image, in the pinhole image the controller uses
            return undistort_tips(p.uv, spec.camera), p.confidence

        return perceive
    from scopepilot.vision import TipPipeline, load_detector
    from scopepilot.vision.pipeline import PerceptionConfig

    # the camera file's distortion: TipPipeline undistorts the tips before fusing them
    pipeline = TipPipeline(load_detector(spec.model, threads=spec.threads), PerceptionConfig(), camera=spec.camera)

    def perceive(image):
        res = pipeline.process(image)
        tp = res.tracking_point
        used = [k for k, w in enumerate(tp.weights) if w > 0] if tp is not None else []
        uv = np.array([[res.tips[k].u, res.tips[k].v] for k in used], float).reshape(-1, 2)
        # Eq. 14: confidence × class weight, so that a held tip keeps the weight it was found with
        return uv, np.array([tp.weights[k] for k in used], float)

    return perceive


def _worker(spec: PerceptionSpec, conn, pose, shm_name: str, stop) -> None:
    """The perception process's main function (see the module docstring)."""
    import os

    realtime = False
    if spec.realtime_priority is not None and hasattr(os, "sched_setscheduler"):
        try:  # threads started below inherit the policy
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(spec.realtime_priority))
            realtime = True
        except OSError:
            pass
    if spec.nice > 0 and not realtime:
        try:
            os.nice(spec.nice)  # threads started below inherit it
        except OSError:
            pass
    try:
        from scopepilot.runtime.sources import instrument_priority
        from scopepilot.vision.tip_tracks import TipTrackConfig, TipTracks

        shm = shared_memory.SharedMemory(name=shm_name)
        frames, stamps = _views(shm, (spec.camera.height, spec.camera.width, 3))
        perceive = _perceiver(spec)
        tracks = TipTracks(TipTrackConfig.from_mapping(spec.tracks))
        priorities = None
        if spec.kind == "digital-twin":
            priorities = np.array([inst.priority for inst in spec.scenario.instruments], float)
        newest, faults = _Newest(), _Faults()
        ready = threading.Event()
        if spec.kind == "digital-twin":
            capture = threading.Thread(target=_capture_twin, args=(spec, newest, stop, faults, pose, ready),
                                       daemon=True)
        else:
            capture = threading.Thread(target=_capture_stream, args=(spec, newest, stop, faults, pose), daemon=True)
            ready.set()
        capture.start()
        ready.wait(60.0)
        time.sleep(0.01)
        if newest.error is not None:
            conn.send(("failed", newest.error))
            return
    except Exception as exc:  # noqa: BLE001  the model or the camera: start() reports it
        conn.send(("failed", f"{type(exc).__name__}: {exc}"))
        return
    conn.send("ready")
    seq = 0
    try:
        while not stop.is_set():
            while conn.poll():
                msg = conn.recv()
                if isinstance(msg, tuple) and msg[0] == "fault":
                    _, name, value = msg
                    if name == "stall":
                        faults.stall = bool(value)
                    elif name == "drop":
                        faults.drop = int(value)
                    elif name == "latency":
                        faults.latency = float(value)
                    else:
                        faults.detector = int(value)
            item = newest.take(0.05)
            if item is None:
                if newest.done:
                    break
                continue
            index, t, image, truth_uv = item
            if faults.drop > 0:
                faults.drop -= 1
                continue
            bgr = image.bgr if hasattr(image, "bgr") else image
            p0 = time.perf_counter()
            error = None
            try:
                if faults.detector > 0:
                    faults.detector -= 1
                    raise RuntimeError("injected detector exception")
                if bgr.shape != frames.shape[1:]:
                    raise ValueError(f"frame of {bgr.shape[1]}×{bgr.shape[0]} px, but the camera file says "
                                     f"{frames.shape[2]}×{frames.shape[1]}")
                uv, conf = perceive(image)
                tracked = tracks.update(t, uv, conf)
                priority = None
                if priorities is not None:
                    priority = instrument_priority(tracked.uv, truth_uv, priorities, spec.match_px)
            except Exception as exc:  # noqa: BLE001  a failed frame is reported, never fatal
                error = f"{type(exc).__name__}: {exc}"
                tracked = None
            perceive_s = time.perf_counter() - p0
            slot = seq % SLOTS
            if error is None:
                stamps[slot] = -1  # being written
                frames[slot] = bgr
                stamps[slot] = seq
            if faults.latency > 0:
                time.sleep(faults.latency)
            empty2, empty = np.zeros((0, 2)), np.zeros(0)
            conn.send(TipResult(
                seq=seq, frame=index, capture_time=t,
                uv=tracked.uv if tracked is not None else empty2,
                confidence=tracked.confidence if tracked is not None else empty,
                priority=priority if tracked is not None else None,
                detected=(tracked.count - tracked.held) if tracked is not None else 0,
                error=error, slot=slot if error is None else -1, perceive_s=perceive_s,
                frames_captured=newest.captured, frames_dropped=newest.dropped))
            seq += 1
    except (BrokenPipeError, EOFError, OSError):
        pass  # the control process went away
    except Exception:  # noqa: BLE001
        try:
            conn.send(("died", traceback.format_exc(limit=3)))
        except OSError:
            pass
    finally:
        stop.set()
        try:
            shm.close()
        except Exception:  # noqa: BLE001
            pass


__all__ = ["SLOTS", "PerceptionSpec", "TipResult", "PerceptionError", "PerceptionProcess"]
