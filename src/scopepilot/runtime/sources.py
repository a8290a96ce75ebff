"""Observation sources: where the one control loop gets the newest instrument tips each period.

A source answers one call, ``observe(now, measured) → Observation``: the newest
observation available at ``now`` (s, the loop's clock), given the arm as measured in this
period (the simulated sources look from the measured lens pose). The observation is built
once, when its frame arrives (:meth:`Observation.build`): pixels, bearings, pixel
distances, the weights γ and the fused tracking point, the weighted object distance,
confidences, class priorities and the capture time. Every later period that finds no newer
frame gets the same object back; its age (``now − capture_time``) is what the supervisor
calls stale.

=========================  ================================================================
source                     what it sees
=========================  ================================================================
:class:`GeometricSource`   geometric truth: the scenario's tips projected from the measured
                           lens, every period (``simulate``)
:class:`RenderedSource`    the rendered view of the measured lens, perceived, at the camera
                           rate with a latency (``simulate --vision``)
:class:`SyntheticCamera`   the truth as a camera would deliver it (rate, latency) with the
                           faults a camera has: stall, dropped frames, latency spike,
                           detector exception (fault-injection tests; the cheap twin)
:class:`FedSource`         observations pushed by a caller that reads frames itself
                           (``track`` on a video, a folder or a camera)
:class:`ProcessSource`     the newest result of the perception process (``run``: a camera,
                           a video played at its rate, or the digital twin)
=========================  ================================================================

Class priority reaches the controller from every source: a scenario's instrument priority
(geometric truth; through the rendered view a detection takes the priority of the
instrument whose true tip it lies on, :func:`instrument_priority`, **[R]**), or the class
weight of the detection's class (``track`` and ``run`` on a camera).
"""

from __future__ import annotations

import bisect
import math
import time
from collections import deque
from dataclasses import dataclass, field
from functools import cached_property
from typing import Callable, Protocol, Sequence

import numpy as np

from scopepilot.camera.pinhole import PinholeCamera
from scopepilot.control.space_vector import tracking_weights
from scopepilot.control.state import TipObservation
from scopepilot.vision.tip_tracks import TipTracks, greedy_match

#: a lens this little below L_1 (m) still counts as inside the cavity: the safety layer's floor puts it at
#: L_1 exactly, and forward kinematics give that back to within 1e-12 m
CAVITY_TOLERANCE_M = 1e-9

NO_TIPS = TipObservation(uv=np.zeros((0, 2)))
"""What the controller is given when tracking is off: with no tip only the depth band, the
insertion safety and the roll act (the laws' own no-tip branch)."""


# ------------------------------------------------------------------ the observation
@dataclass(frozen=True, eq=False)
class Observation:
    """The instrument tips of one frame, as every consumer needs them; built once per frame (or once per
    period by a source that moves the tips with the lens, keeping the frame's index and capture time).

    The pixel-derived quantities (bearings, pixel distances, the fused point) are computed
    on first use and then kept: at 500 Hz on geometric truth most periods need none of them.

    Attributes
    ----------
    capture_time : float
        When the frame was taken (s, the loop's clock); ``-inf`` before the first frame.
    tips : TipObservation
        What the controller takes: ``uv`` (N, 2) px (undetected tips absent, never NaN),
        camera-frame points ``cam_p`` (m) when known, ``confidence``, ``priority``, ``sharpness``.
    weights : (N,) ndarray
        γ of the controller's weighting (sum 1): equal, or priority × confidence.
    d_obj : float
        Weighted object distance ``Σ γ_k z_k`` along the optical axis (m) when depth is
        known (geometric truth), NaN otherwise.
    detected : int
        Tips *found* in this frame; the others were held between frames
        (:mod:`scopepilot.vision.tip_tracks`). The supervisor's tip age counts only found ones.
    camera : PinholeCamera or None
        The intrinsics the pixels are in.
    frame : int
        Index of the frame (−1 before the first).
    error : str or None
        Why perception failed on this frame (detector exception, dead worker); the tips are
        then empty.
    image : ndarray or None
        The frame itself (BGR) when the source shares it, for a logger or the console.
    """

    capture_time: float
    tips: TipObservation
    weights: np.ndarray
    d_obj: float
    detected: int
    camera: PinholeCamera | None = None
    frame: int = -1
    error: str | None = None
    image: np.ndarray | None = None

    @property
    def uv(self) -> np.ndarray:
        """Tip positions (N, 2) (px)."""
        return self.tips.uv

    @property
    def frame_key(self) -> tuple[int, float]:
        """What tells frames apart: index and capture time (a source may rebuild a frame's
        observation every period, so the object itself does not)."""
        return (self.frame, self.capture_time)

    @property
    def count(self) -> int:
        """Tips the controller sees (found and held)."""
        return len(self.tips.uv)

    @property
    def held(self) -> int:
        """Tips held from earlier frames, not found in this one."""
        return self.count - self.detected

    @property
    def confidence(self) -> np.ndarray | None:
        return self.tips.confidence

    @property
    def priority(self) -> np.ndarray | None:
        return self.tips.priority

    @cached_property
    def bearings(self) -> np.ndarray:
        """Viewing rays ``K⁻¹·[u, v, 1]`` (N, 3) (camera frame, z = 1): the directions the
        space-vector law works from when depth is unknown."""
        if not self.count:
            return np.zeros((0, 3))
        cam = self.camera
        uv = self.tips.uv
        return np.column_stack(((uv[:, 0] - cam.u0) / cam.fu, (uv[:, 1] - cam.v0) / cam.fv, np.ones(self.count)))

    @cached_property
    def d_px(self) -> np.ndarray:
        """Pixel distance of each tip from the principal point (N,) (px)."""
        if not self.count:
            return np.zeros(0)
        return np.hypot(self.tips.uv[:, 0] - self.camera.u0, self.tips.uv[:, 1] - self.camera.v0)

    @cached_property
    def fused_uv(self) -> np.ndarray:
        """The fused tracking point ``Σ γ_k uv_k`` (2,) (px); NaN without a tip."""
        return self.weights @ self.tips.uv if self.count else np.full(2, np.nan)

    @classmethod
    def build(cls, camera: PinholeCamera, capture_time: float, uv: np.ndarray, weighting: str = "equal", *,
              confidence: np.ndarray | None = None, priority: np.ndarray | None = None,
              cam_p: np.ndarray | None = None, detected: int | None = None, sharpness: float | None = None,
              frame: int = -1, error: str | None = None, image: np.ndarray | None = None) -> "Observation":
        """The observation of one frame.

        Parameters
        ----------
        camera : PinholeCamera
            Intrinsics (px).
        capture_time : float
            When the frame was taken (s).
        uv : (N, 2) array
            Tips (px), only those seen.
        weighting : {"equal", "priority"}
            The controller's γ weighting (``params.tracking.weighting``), so that the fused
            point and ``d_obj`` are the ones the controller forms.
        confidence, priority : (N,) arrays, optional
            Detection confidences in [0, 1], class priorities ≥ 0.
        cam_p : (N, 3) array, optional
            The tips in the camera frame (m), when known.
        detected : int, optional
            How many of the tips (the first ones) were found in this frame; default all.
        sharpness : float, optional
            Image sharpness, for AEHR's sharpness-driven focus.
        frame, error, image
            See the class attributes.
        """
        uv = np.asarray(uv, dtype=float).reshape(-1, 2)
        n = len(uv)
        gamma = tracking_weights(priority, confidence, n, weighting)
        d_obj = float(gamma @ cam_p[:, 2]) if (cam_p is not None and n) else math.nan
        tips = TipObservation(uv=uv, cam_p=cam_p, confidence=confidence, priority=priority, sharpness=sharpness)
        return cls(capture_time=float(capture_time), tips=tips, weights=gamma, d_obj=d_obj,
                   detected=n if detected is None else int(detected), camera=camera, frame=frame, error=error,
                   image=image)

    @classmethod
    def nothing(cls, capture_time: float = -math.inf, error: str | None = None, frame: int = -1) -> "Observation":
        """No tip: before the first frame (``capture_time = -inf``), or a frame perception failed on."""
        return cls(capture_time=capture_time, tips=NO_TIPS, weights=np.zeros(0), d_obj=math.nan, detected=0,
                   frame=frame, error=error)


class ObservationSource(Protocol):
    """Anything the control loop can ask for the newest observation."""

    def observe(self, now: float, measured) -> Observation:
        """The newest observation available at ``now`` (s); ``measured`` is this period's
        :class:`~scopepilot.robot.safe_arm.ArmMeasurement` (``None`` when the arm could not be read)."""
        ...


# ------------------------------------------------------------------ the instruments' truth
class InstrumentTips:
    """Where a scenario's instrument tips are (base frame, m), at any time or on a sampled clock.

    Parameters
    ----------
    instruments : sequence of InstrumentConfig
        The scenario's instruments (trajectory, priority, name).
    times : (n,) array, optional
        A run's control times (s): the positions are then computed once, vectorised, and
        looked up (the simulator's time series stores the same table).
    """

    def __init__(self, instruments: Sequence, times: np.ndarray | None = None) -> None:
        self.trajectories = [inst.trajectory for inst in instruments]
        self.names = [inst.name for inst in instruments]
        self.priority = np.array([inst.priority for inst in instruments], dtype=float)
        self.times = None if times is None else np.asarray(times, dtype=float)
        self.table = None if times is None else np.stack([tr.positions(self.times) for tr in self.trajectories],
                                                          axis=1)  # (n, N, 3)
        self._cursor = 0

    def __len__(self) -> int:
        return len(self.trajectories)

    def at(self, t: float) -> np.ndarray:
        """Tip positions ``(N, 3)`` (m) at ``t`` (s)."""
        if self.table is not None:
            k = self._cursor  # a run asks for its times in order: try the next one first
            if not (k < len(self.times) and abs(self.times[k] - t) <= 1e-9):
                k = int(np.searchsorted(self.times, t - 1e-9))
            if k < len(self.times) and abs(self.times[k] - t) <= 1e-9:
                self._cursor = k + 1
                return self.table[k]
        return np.stack([tr.positions(np.array([t]))[0] for tr in self.trajectories])


@dataclass(frozen=True)
class TrueTips:
    """The true tips at one period, for a simulator's record (px, m)."""

    uv: np.ndarray  # (N, 2), NaN behind the lens
    z: np.ndarray  # (N,) depth along the optical axis (m)
    world: np.ndarray  # (N, 3) base frame (m)
    cam_p: np.ndarray  # (N, 3) camera frame (m)


def instrument_priority(uv: np.ndarray, true_uv: np.ndarray, priority: np.ndarray, match_px: float,
                        default: float = 1.0) -> np.ndarray:
    """Class priority of each perceived tip in a simulation: that of the instrument whose true
    tip it lies on (nearest first, within ``match_px``), ``default`` for a tip that matches none.

    The rendered view has the instruments' classes but the shipped detector reports no
    priority; in a simulation the instrument a detection belongs to is known, so its
    scenario priority stands for the class weight a clinical detector would give **[R]**.
    """
    out = np.full(len(uv), float(default))
    seen = np.all(np.isfinite(true_uv), axis=1)
    idx = np.flatnonzero(seen)
    for i, j, _ in greedy_match(np.asarray(uv, float).reshape(-1, 2), true_uv[seen], match_px):
        out[i] = priority[idx[j]]
    return out


# ------------------------------------------------------------------ geometric truth
class GeometricSource:
    """The scenario's tips projected from the measured lens, every period (``simulate``).

    Tips behind the lens are not seen; every tip in front is, inside the image or not,
    with its camera-frame position (the controllers then use true depth). A lens inserted
    less than ``blind_below`` (the cavity's ``L_1``) sits in the abdominal wall or the trocar
    and sees nothing: the observation has no tip (the truth is still recorded).

    Parameters
    ----------
    camera : PinholeCamera
    tips : InstrumentTips
    weighting : str
        The controller's γ weighting.
    blind_below : float
        Insertion (m) below which the lens is outside the cavity; 0: never blind.
    """

    def __init__(self, camera: PinholeCamera, tips: InstrumentTips, weighting: str = "equal",
                 blind_below: float = 0.0) -> None:
        self.camera = camera
        self.tips = tips
        self.weighting = weighting
        self.blind_below = float(blind_below)
        self.truth: TrueTips | None = None
        self._last = Observation.nothing()
        self._frames = 0

    def observe(self, now: float, measured) -> Observation:
        if measured is None:  # the arm could not be read: nothing new can be seen
            return self._last
        T = measured.lens.base_T_cam
        world = self.tips.at(now)
        cam_p = (world - T[:3, 3]) @ T[:3, :3]
        z = cam_p[:, 2]
        uv = self.camera.project(cam_p)  # NaN behind the lens: the scope cannot see them
        self.truth = TrueTips(uv=uv, z=z, world=world, cam_p=cam_p)
        seen = z > 0
        if self.blind(measured):
            seen = np.zeros_like(seen)  # outside the cavity: the inside of the trocar, no tip
        self._last = Observation.build(self.camera, now, uv[seen], self.weighting, cam_p=cam_p[seen],
                                       priority=self.tips.priority[seen], frame=self._frames)
        self._frames += 1
        return self._last

    def blind(self, measured) -> bool:
        """Whether the measured lens is outside the cavity (inserted less than ``blind_below``)."""
        return measured is not None and measured.lens.insertion < self.blind_below - CAVITY_TOLERANCE_M


# ------------------------------------------------------------------ a camera, delivered late
@dataclass
class CameraFaults:
    """Faults of a camera and its perception, injected by tests (one method each, as
    :class:`~scopepilot.robot.simulated.FaultInjector` does for the arm)."""

    stalled: bool = False
    drop: int = 0  # frames still to drop
    extra_latency_s: float = 0.0  # added to the latency of the frames taken while set
    fail: int = 0  # frames on which the detector still raises

    def stall(self) -> None:
        """The camera stops delivering frames (a frozen driver, an unplugged cable)."""
        self.stalled = True

    def resume(self) -> None:
        self.stalled = False

    def drop_frames(self, n: int) -> None:
        """The next ``n`` frames are lost on the way (taken, never delivered)."""
        self.drop = int(n)

    def latency_spike(self, extra_s: float) -> None:
        """Frames taken from now on arrive ``extra_s`` (s) later; 0 ends the spike."""
        self.extra_latency_s = float(extra_s)

    def detector_exception(self, n: int = 1) -> None:
        """The detector raises on the next ``n`` frames."""
        self.fail = int(n)


class SyntheticCamera:
    """Geometric truth as a camera delivers it: frames at ``rate``, each known ``latency`` later.

    A cheap stand-in for the rendered view (no renderer, no detector) that has a camera's
    timing and its faults (:class:`CameraFaults`): the fault-injection tests run on it.

    Parameters
    ----------
    truth : GeometricSource
        What the camera sees (from the measured lens).
    rate : float
        Frames per second (Hz).
    latency : float
        Capture to result (s).
    """

    def __init__(self, truth: GeometricSource, rate: float = 30.0, latency: float = 0.05) -> None:
        if not (rate > 0 and latency >= 0):
            raise ValueError(f"synthetic camera: rate must be > 0 Hz and latency ≥ 0 s, got {rate}, {latency}")
        self.truth = truth
        self.period = 1.0 / rate
        self.latency = latency
        self.faults = CameraFaults()
        self._t0: float | None = None
        self._due = 0  # index of the next frame the camera's clock takes
        self._pending: list[tuple[float, Observation]] = []
        self._current = Observation.nothing()
        self.frames_taken = 0
        self.frames_dropped = 0

    def observe(self, now: float, measured) -> Observation:
        if self._t0 is None:
            self._t0 = now
        if now + 1e-12 >= self._t0 + self._due * self.period:
            self._take(now, measured)
            self._due = math.floor((now + 1e-12 - self._t0) / self.period) + 1
        while self._pending and self._pending[0][0] <= now + 1e-12:
            self._current = self._pending.pop(0)[1]
        return self._current

    def _take(self, now: float, measured) -> None:
        f = self.faults
        if f.stalled or measured is None:
            return
        self.frames_taken += 1
        if f.drop > 0:
            f.drop -= 1
            self.frames_dropped += 1
            return
        seen = self.truth.observe(now, measured)
        if f.fail > 0:
            f.fail -= 1
            seen = Observation.nothing(capture_time=now, error="RuntimeError: injected detector exception",
                                       frame=seen.frame)
        else:  # a camera has no depth: bearings only, as with perception
            seen = Observation.build(self.truth.camera, now, seen.uv, self.truth.weighting,
                                     priority=seen.priority, frame=seen.frame)
        self._pending.append((now + self.latency + f.extra_latency_s, seen))
        self._pending.sort(key=lambda p: p[0])


# ------------------------------------------------------------------ the camera moved since the frame
def compensate_ego_motion(uv: np.ndarray, camera: PinholeCamera, base_T_then: np.ndarray, base_T_now: np.ndarray,
                          depth: float) -> np.ndarray:
    """Where tips seen at ``uv`` (N, 2) px from the lens pose ``base_T_then`` appear from ``base_T_now``.

    **[R]** The perceived tips are a frame old (the perception latency and the camera's
    frame interval, 50–83 ms in the vision loop) while the lens keeps moving; a law acting
    on the old pixels over-corrects and the image oscillates. Each tip is placed at
    ``depth`` (m) along its viewing ray from the old pose, taken as still in the world,
    and projected from the new pose: the rotation of the camera is compensated exactly, its
    translation (the lens swings about the RCM) as well as the depth guess is right. Tips
    that would fall behind the lens are left as they were.
    """
    uv = np.asarray(uv, dtype=float).reshape(-1, 2)
    if not len(uv):
        return uv
    rays = np.column_stack(((uv[:, 0] - camera.u0) / camera.fu, (uv[:, 1] - camera.v0) / camera.fv, np.ones(len(uv))))
    world = (rays * depth) @ base_T_then[:3, :3].T + base_T_then[:3, 3]
    cam_now = (world - base_T_now[:3, 3]) @ base_T_now[:3, :3]
    out = uv.copy()
    front = cam_now[:, 2] > 1e-6
    out[front] = camera.project(cam_now[front])
    return out


# ------------------------------------------------------------------ the rendered view, perceived
@dataclass
class RenderTimings:
    """What rendering and perception cost (s), one entry per frame."""

    render_s: list[float] = field(default_factory=list)
    perceive_s: list[float] = field(default_factory=list)


class RenderedSource:
    """The endoscope view rendered from the measured lens and perceived (``simulate --vision``).

    Timing: frame ``k`` is taken at ``t_k = t_0 + k / camera_rate`` from the lens pose and the
    tips of that period; its result is available from ``t_k + latency``; the loop sees the
    newest available result (``Observation.nothing()`` before the first). Perception's
    tips are carried between frames by ``tracks`` (a missed tip is held a moment) and take
    their instrument's priority (:func:`instrument_priority`).

    Parameters
    ----------
    scene : EndoscopeScene
    renderer : EndoscopeRenderer
        Open, for ``scene``.
    perception : Perception
        Rendered frame → perceived tips (:mod:`scopepilot.render.perception`).
    truth : GeometricSource
        The true tips (for the scene, the priorities and the simulator's record).
    camera_rate : float
        Hz.
    latency : float
        s.
    tracks : TipTracks
    optics : OpticsConfig
        Optical effects applied to each frame.
    rng : numpy Generator
        For the optics.
    match_px : float
        The evaluation's match gate (px); a perceived tip takes the priority of the nearest
        true tip within three times it (:func:`instrument_priority`).
    segmentation : callable, optional
        ``segmentation(frame_index) → bool``: render the depth + segmentation pass for that
        frame (the perception or an evaluation needs it).
    on_frame : callable, optional
        ``on_frame(t, frame_index, base_T_cam, rendered, perceived, tracked, truth)`` after each frame.
    ego_motion_depth : float or None
        With a depth (m), the newest frame's tips are moved each period to where the lens'
        own motion since that frame puts them (:func:`compensate_ego_motion`); ``None``:
        the frame's pixels as perceived.
    """

    def __init__(self, scene, renderer, perception, truth: GeometricSource, *, camera_rate: float, latency: float,
                 tracks: TipTracks, optics, rng: np.random.Generator, match_px: float,
                 segmentation: Callable[[int], bool] | None = None, on_frame: Callable | None = None,
                 ego_motion_depth: float | None = None) -> None:
        self.ego_motion_depth = ego_motion_depth
        self._poses: dict[int, np.ndarray] = {}  # frame → the lens pose it was taken from
        self.scene = scene
        self.renderer = renderer
        self.perception = perception
        self.truth_source = truth
        self.camera = truth.camera
        self.period = 1.0 / camera_rate
        self.latency = latency
        self.tracks = tracks
        self.optics = optics
        self.rng = rng
        self.match_px = match_px
        self.segmentation = segmentation or (lambda k: getattr(perception, "needs_segmentation", True))
        self.on_frame = on_frame
        self.frames = 0
        self.timings = RenderTimings()
        self.truth_observation = Observation.nothing()
        self._t0: float | None = None
        self._pending: list[tuple[float, Observation]] = []
        self._current = Observation.nothing()

    @property
    def truth(self) -> TrueTips | None:
        return self.truth_source.truth

    def observe(self, now: float, measured) -> Observation:
        # the truth of this period: what the record scores (and what d_obj weighs) as in the geometric run
        self.truth_observation = self.truth_source.observe(now, measured)
        if self._t0 is None:
            self._t0 = now
        if measured is not None and now + 1e-12 >= self._t0 + self.frames * self.period:  # the camera takes a frame
            self._take(now, measured.lens.base_T_cam, self.truth_source.blind(measured))
        while self._pending and self._pending[0][0] <= now + 1e-12:
            self._current = self._pending.pop(0)[1]
        cur = self._current
        if self.ego_motion_depth is None or measured is None or not cur.count or cur.frame not in self._poses:
            return cur
        if self.truth_source.blind(measured):
            return Observation.nothing(capture_time=cur.capture_time, frame=cur.frame)
        uv = compensate_ego_motion(cur.uv, self.camera, self._poses[cur.frame], measured.lens.base_T_cam,
                                   self.ego_motion_depth)
        return Observation.build(self.camera, cur.capture_time, uv, self.truth_source.weighting,
                                 confidence=cur.confidence, priority=cur.priority, detected=cur.detected,
                                 frame=cur.frame, image=cur.image)

    def _take(self, t: float, base_T_cam: np.ndarray, blind: bool = False) -> None:
        """Render, perceive and queue frame ``k``; a ``blind`` lens (outside the cavity) sees a dark
        frame with no tip: the renderer's scene has no abdominal wall, so it would show the cavity."""
        from scopepilot.render.optics import apply_optics

        truth = self.truth
        k = self.frames
        r0 = time.perf_counter()
        self.scene.pose(base_T_cam, truth.world, t)
        frame = self.renderer.render(segmentation=self.segmentation(k))
        tissue = frame.instrument < 0 if frame.has_segmentation else None
        image = apply_optics(frame.bgr, frame.depth, self.optics, self.rng, camera=self.camera, tissue=tissue)
        if image is not frame.bgr:
            frame = type(frame)(image, frame.depth, frame.instrument, frame.tip_region, frame.geom)
        if blind:
            blank = None if frame.instrument is None else np.full_like(frame.instrument, -1)
            frame = type(frame)(np.zeros_like(frame.bgr), frame.depth, blank, frame.tip_region, frame.geom)
        r1 = time.perf_counter()
        perceived = self.perception(frame)
        self.timings.perceive_s.append(time.perf_counter() - r1)
        self.timings.render_s.append(r1 - r0)
        ego = None
        if self.ego_motion_depth is not None and k - 1 in self._poses:
            then = self._poses[k - 1]
            ego = lambda uv: compensate_ego_motion(uv, self.camera, then, base_T_cam, self.ego_motion_depth)  # noqa: E731
        tracked = self.tracks.update(t, perceived.uv, perceived.confidence, ego_motion=ego)
        # identity, not accuracy: a perceived tip may sit a little more than match_px from its
        # true tip (a jaw cut by another instrument pulls its centroid) and is still that instrument's
        priority = instrument_priority(tracked.uv, truth.uv, self.truth_source.tips.priority, 3.0 * self.match_px)
        obs = Observation.build(self.camera, t, tracked.uv, self.truth_source.weighting,
                                confidence=tracked.confidence, priority=priority,
                                detected=tracked.count - tracked.held, frame=k, image=frame.bgr)
        self._pending.append((t + self.latency, obs))
        self._poses[k] = np.array(base_T_cam, dtype=float)
        for old in [f for f in self._poses if f < k - 64]:  # frames long superseded
            del self._poses[old]
        if self.on_frame is not None:
            self.on_frame(t, k, base_T_cam, frame, perceived, tracked, truth)
        self.frames += 1


# ------------------------------------------------------------------ pushed by a caller
class FedSource:
    """Observations pushed by a caller that reads and perceives frames itself (``track``).

    :meth:`put` the frame's observation, then step the loop: :meth:`observe` returns the
    newest one put (``Observation.nothing()`` before the first).
    """

    def __init__(self) -> None:
        self._current = Observation.nothing()

    def put(self, observation: Observation) -> None:
        self._current = observation

    def observe(self, now: float, measured) -> Observation:
        return self._current


# ------------------------------------------------------------------ the perception process
class ProcessSource:
    """The newest result of a :class:`~scopepilot.runtime.perception_process.PerceptionProcess`.

    Each period drains what the process sent since the last one and keeps the newest (the
    loop never waits for perception); an observation is built once per new result. The
    process reporting a failure, or dying, gives an observation with ``error`` set.

    **[R]** The result is a capture-to-result latency old (50–150 ms on a 2-core host), and
    the lens kept moving meanwhile. With ``ego_motion_depth`` the tips are moved every
    period to where the lens' own motion since the capture puts them
    (:func:`compensate_ego_motion`, the lens pose at capture looked up in the measured poses
    of the last periods), as the simulator's vision loop does: acting on the old pixels, the
    law over-corrects, and an arm that follows its commands at once (the simulated one) swung
    past the instruments and lost them (inside R 0.57–0.92 in 7 of 15 IV-D twin runs on a
    loaded 2-core host; 1 of 13 with it). Such an observation is a new object each period with the
    frame's index and capture time (consumers tell frames apart by those).

    Parameters
    ----------
    process : PerceptionProcess
        Started.
    camera : PinholeCamera
        The intrinsics perception works with (px).
    weighting : str
        The controller's γ weighting.
    images : bool
        Copy each new frame out of shared memory for a logger or the console (costs a copy).
    pose_sink : callable, optional
        ``pose_sink(t, base_T_cam)`` each period with the measured lens (the digital twin
        renders from it).
    ego_motion_depth : float or None
        The depth (m) along each tip's ray at which the compensation places it; ``None``:
        the tips as perceived.
    """

    #: how far back the measured lens poses are kept (s): a result older than this is not moved
    POSE_HISTORY_S = 1.0

    def __init__(self, process, camera: PinholeCamera, weighting: str = "equal", images: bool = False,
                 pose_sink: Callable[[float, np.ndarray], None] | None = None,
                 ego_motion_depth: float | None = None) -> None:
        self.process = process
        self.camera = camera
        self.weighting = weighting
        self.images = images
        self.pose_sink = pose_sink
        self.ego_motion_depth = ego_motion_depth
        self._poses: deque[tuple[float, np.ndarray]] = deque()  # (loop time, base_T_cam), oldest first
        self._current = Observation.nothing()
        self.results = 0

    def observe(self, now: float, measured) -> Observation:
        if measured is not None:
            if self.pose_sink is not None:
                self.pose_sink(now, measured.lens.base_T_cam)
            if self.ego_motion_depth is not None:
                self._poses.append((now, measured.lens.base_T_cam))
                while self._poses[0][0] < now - self.POSE_HISTORY_S:
                    self._poses.popleft()
        msg = self.process.latest()
        if msg is not None:
            self.results += 1
            image = self.process.frame(msg) if self.images and msg.error is None else None
            if msg.error is not None:
                self._current = Observation.nothing(capture_time=msg.capture_time, error=msg.error, frame=msg.frame)
            else:
                self._current = Observation.build(self.camera, msg.capture_time, msg.uv, self.weighting,
                                                  confidence=msg.confidence, priority=msg.priority,
                                                  detected=msg.detected, frame=msg.frame, image=image)
        elif not self.process.alive() and self._current.error is None:
            self._current = Observation.nothing(capture_time=self._current.capture_time,
                                                error="perception process died", frame=self._current.frame)
        return self._moved(self._current, measured)

    def _pose_at(self, t: float) -> np.ndarray | None:
        """The measured lens pose of the last period at or before ``t``; ``None`` outside the history."""
        if not self._poses or t < self._poses[0][0]:
            return None
        i = bisect.bisect_right(self._poses, t, key=lambda e: e[0])
        return self._poses[i - 1][1]

    def _moved(self, cur: Observation, measured) -> Observation:
        if self.ego_motion_depth is None or measured is None or not cur.count:
            return cur
        then = self._pose_at(cur.capture_time)
        if then is None:
            return cur
        uv = compensate_ego_motion(cur.uv, self.camera, then, measured.lens.base_T_cam, self.ego_motion_depth)
        return Observation.build(self.camera, cur.capture_time, uv, self.weighting, confidence=cur.confidence,
                                 priority=cur.priority, detected=cur.detected, frame=cur.frame, image=cur.image)


__all__ = ["CAVITY_TOLERANCE_M", "NO_TIPS", "Observation", "ObservationSource", "InstrumentTips", "TrueTips", "instrument_priority",
           "GeometricSource", "CameraFaults", "SyntheticCamera", "compensate_ego_motion", "RenderTimings", "RenderedSource", "FedSource",
           "ProcessSource"]
