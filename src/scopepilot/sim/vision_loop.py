"""The closed loop through vision: render the endoscope view, perceive the tips, control, move.

Timing::

    camera   frame k is taken at t_k = k / camera_rate from the lens pose and the tips at t_k
    vision   its tips are known from t_k + latency on (the perception latency)
    control  every dt, the controller sees the newest frame whose result is available, or
             nothing yet; when that frame has no detection the lens holds still (zero
             velocity, roll kept)

so the measurement used at time t comes from the frame taken at t − latency (rounded down
to the camera's clock). Perception is scored against the rendered truth (labels from the
depth + segmentation pass) on every ``evaluate_every``-th frame. Only detected tips reach
the controller (``cam_p`` is ``None``: the space-vector law then works from bearings),
carried between frames by :class:`~scopepilot.vision.tip_tracks.TipTracks` (a missed tip is
held ``tracks.hold_s``; the time series counts ``detections``, the tips found after merging
duplicates, and ``tips_held`` apart). The tracking metrics use the true tips, as in the
geometric run, so the two compare; the vision metrics add ``detection_recall`` (visible
true tips matched by a detection within ``match_px``), ``tip_error_median_px`` (matched
detection to true tip), ``barycenter_error_median_px`` (to the centroid of the tip's
rendered jaws, what Algorithm B estimates; see :mod:`scopepilot.render.evaluate`) and
``perception_latency_ms``.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np

from scopepilot.control.state import ControllerMemory, TipObservation
from scopepilot.render.labels import VISIBLE, tip_labels
from scopepilot.render.optics import OpticsConfig, apply_optics
from scopepilot.render.perception import DetectorPerception, MaskPerception, Perception
from scopepilot.render.renderer import EndoscopeRenderer
from scopepilot.render.scene import EndoscopeScene, SceneConfig
from scopepilot.sim.loop import ClosedLoopSimulator, SimulationResult, new_timeseries, record_step
from scopepilot.sim.scenario import Scenario
from scopepilot.vision.tip_tracks import TipTrackConfig, TipTracks, TrackedTips, greedy_match


#: how the loop dresses the scene unless told: as the data sets, less the anti-aliasing
LOOP_SCENE = SceneConfig(msaa_samples=0)


@dataclass(frozen=True)
class VisionLoopConfig:
    """Camera and perception timing of the vision loop (s, Hz, px)."""

    camera_rate: float = 30.0
    latency: float = 0.05
    match_px: float = 25.0
    optics: OpticsConfig = OpticsConfig(specular=False)
    #: score perception against the rendered truth on every n-th frame (the truth needs the
    #: depth + segmentation pass, which costs as much as the colour image; the loop itself
    #: sees every frame either way)
    evaluate_every: int = 3
    #: how the tips are carried between frames (:mod:`scopepilot.vision.tip_tracks`); a tip the
    #: detector misses is held ``hold_s`` (0: only each frame's own detections, as the seed)
    tracks: TipTrackConfig = TipTrackConfig()

    def __post_init__(self) -> None:
        if not 0.5 <= self.camera_rate <= 1000.0:
            raise ValueError(f"vision.camera_rate: must be in [0.5, 1000] Hz, got {self.camera_rate}")
        if not 0.0 <= self.latency <= 2.0:
            raise ValueError(f"vision.latency: must be in [0, 2] s, got {self.latency}")
        if self.evaluate_every < 1:
            raise ValueError(f"vision.evaluate_every: must be ≥ 1 (every n-th frame), got {self.evaluate_every}")


def make_perception(kind: str, model_path: str | Path | None = None) -> Perception:
    """``detector`` (the shipped ONNX pipeline) or ``mask`` (segmentation of the render)."""
    if kind == "detector":
        return DetectorPerception(model_path)
    if kind == "mask":
        return MaskPerception()
    raise ValueError(f"vision.perception: unknown perception {kind!r}; choose 'detector' or 'mask'")


class VisionLoopSimulator(ClosedLoopSimulator):
    """:class:`ClosedLoopSimulator` whose controller sees only what perception finds in rendered frames.

    Parameters
    ----------
    scenario, robot, controller
        As for :class:`ClosedLoopSimulator`.
    perception : Perception
        Frame → detected tips (e.g. :func:`make_perception`).
    config : VisionLoopConfig, optional
    scene : SceneConfig, optional
        Default: ``SceneConfig(msaa_samples=0)``. The loop renders without anti-aliasing: the
        detector scores the same on such frames (HO-3 mAP50 0.847 against 0.851 on the
        anti-aliased set, docs/rendering.md) and each frame costs about a third less.
    frame_hook : callable, optional
        ``frame_hook(t, frame, perceived, tracked, true_uv, v_track_cam, held)`` for every
        rendered frame (e.g. the annotated video); ``perceived`` are the frame's detections,
        ``tracked`` (:class:`~scopepilot.vision.tip_tracks.TrackedTips`) what the controller will
        see from it, ``true_uv`` the projected true tips (NaN behind the lens); ``v_track_cam``
        and ``held`` describe the last command.
        Its time is reported as ``recorder_s`` and left out of ``realtime_factor``: a
        recorder is not part of the loop a robot would run.
    """

    def __init__(self, scenario: Scenario, perception: Perception, robot: str | None = None,
                 controller: str | None = None, config: VisionLoopConfig | None = None,
                 scene: SceneConfig | None = None, frame_hook: Callable | None = None) -> None:
        super().__init__(scenario, robot=robot, controller=controller)
        self.perception = perception
        self.vision = config or VisionLoopConfig()
        self.scene = EndoscopeScene(scenario, scene if scene is not None else LOOP_SCENE)
        self.frame_hook = frame_hook

    def run(self, progress: Callable[[int, int], None] | None = None) -> SimulationResult:
        sc = self.scenario
        vc = self.vision
        dt = sc.dt
        n = int(round(sc.duration / dt))
        times = np.arange(n) * dt
        tips_world = np.stack([inst.trajectory.positions(times) for inst in sc.instruments], axis=1)
        cam = self.camera
        params, law = self.params, self.law
        psi_ref = sc.psi_ref
        ts = new_timeseries(times, tips_world)
        ts["held"] = np.zeros(n, dtype=bool)
        ts["detections"] = np.zeros(n, dtype=int)
        ts["tips_held"] = np.zeros(n, dtype=int)
        causes: list[str | None] = [None] * n
        memory = ControllerMemory()
        period = 1.0 / vc.camera_rate
        pending: list[tuple[float, TrackedTips]] = []  # (available from, result), in capture order
        current: TrackedTips | None = None
        tracks = TipTracks(vc.tracks)
        next_frame = 0.0
        frames = 0
        evaluated = 0
        visible_true = 0
        needs_segmentation = getattr(self.perception, "needs_segmentation", True) or vc.optics.needs_depth
        matched_errors: list[float] = []
        centroid_errors: list[float] = []
        compute_s: list[float] = []
        render_s: list[float] = []
        hook_s = 0.0  # the recorder (annotated video): output, not part of the loop's real-time budget
        error = None
        interrupted = False
        done = 0
        every = max(1, n // 100)
        rng = np.random.default_rng(0)
        wall0 = time.perf_counter()
        try:
            with EndoscopeRenderer(self.scene, cam) as renderer:
                for k in range(n):
                    t = times[k]
                    m = self.arm.measure_state(psi_ref)
                    q, lens = m.q, m.lens
                    T = lens.base_T_cam
                    R = T[:3, :3]
                    cam_p = (tips_world[k] - T[:3, 3]) @ R
                    z = cam_p[:, 2]
                    uv_true = cam.project(cam_p)
                    if t + 1e-12 >= next_frame:  # the camera takes a frame now
                        evaluate = frames % vc.evaluate_every == 0
                        r0 = time.perf_counter()
                        self.scene.pose(T, tips_world[k], t)
                        frame = renderer.render(segmentation=evaluate or needs_segmentation)
                        tissue = frame.instrument < 0 if frame.has_segmentation else None
                        image = apply_optics(frame.bgr, frame.depth, vc.optics, rng, camera=cam, tissue=tissue)
                        if image is not frame.bgr:
                            frame = type(frame)(image, frame.depth, frame.instrument, frame.tip_region, frame.geom)
                        r1 = time.perf_counter()
                        perceived = self.perception(frame)
                        compute_s.append(time.perf_counter() - r1)
                        render_s.append(r1 - r0)
                        if evaluate:
                            labels = tip_labels(frame, self.scene, cam, T, tips_world[k])
                            vis = [lab for lab in labels if lab.visibility == VISIBLE and lab.box is not None]
                            keypoints = np.array([lab.uv for lab in vis], float).reshape(-1, 2)
                            visible_true += len(vis)
                            matched_errors += [e for _, _, e in greedy_match(keypoints, perceived.uv, vc.match_px)]
                            centroids = np.array([lab.centroid for lab in vis], float).reshape(-1, 2)
                            centroid_errors += [e for _, _, e in greedy_match(centroids, perceived.uv, vc.match_px)]
                            evaluated += 1
                        tracked = tracks.update(t, perceived.uv, perceived.confidence)
                        pending.append((t + vc.latency, tracked))
                        if self.frame_hook is not None:
                            last = max(k - 1, 0)
                            h0 = time.perf_counter()
                            uv_seen = np.where(z[:, None] > 0, uv_true, np.nan)
                            self.frame_hook(t, frame, perceived, tracked, uv_seen, ts["v_track_cam"][last],
                                            bool(ts["held"][last]))
                            hook_s += time.perf_counter() - h0
                        frames += 1
                        next_frame = frames * period
                    while pending and pending[0][0] <= t + 1e-12:
                        current = pending.pop(0)[1]
                    if current is not None and current.count:
                        obs = TipObservation(uv=current.uv, cam_p=None, confidence=current.confidence)
                        cmd = law(obs, m.scope, memory, cam, params)
                        memory = cmd.memory
                        plan = self.arm.execute_command(m, cmd, dt)
                        ts["detections"][k] = current.count - current.held
                        ts["tips_held"][k] = current.held
                    else:  # nothing detected (or no frame yet): the camera holds still
                        cmd = None
                        plan = self.arm.execute_command(m, None, dt)
                        ts["held"][k] = True
                    record_step(ts, causes, k, q, lens, plan, m.tissue_distance, uv_true, z, cam, psi_ref, cmd, memory)
                    ts["d_obj"][k] = float(np.mean(z[z > 0])) if np.any(z > 0) else np.nan
                    done = k + 1
                    if progress is not None and (done % every == 0 or done == n):
                        progress(done, n)
        except KeyboardInterrupt as exc:  # Ctrl-C, or SIGTERM under sigterm_as_interrupt: keep the steps done
            interrupted = True
            error = f"interrupted ({exc or 'Ctrl-C'}) at t = {done * dt:.3f} s"
        except Exception as exc:  # keep what was computed; the caller writes it and reports
            error = f"{type(exc).__name__} at t = {done * dt:.3f} s: {exc}"
        wall = time.perf_counter() - wall0 - hook_s
        result = self._result(ts, causes, done, wall, error, extra_metrics=self._vision_metrics(
            ts, done, hook_s, frames, evaluated, visible_true, matched_errors, centroid_errors, compute_s, render_s))
        if interrupted:  # _result tells ok from failed only; a run stopped by the user is neither
            result.metrics["status"] = "interrupted"
        return result

    def _vision_metrics(self, ts, done, hook_s, frames, evaluated, visible_true, matched_errors, centroid_errors,
                        compute_s, render_s) -> dict:
        """The metrics only a vision run has: perception scored against the rendered truth, timings (ms)."""
        vc = self.vision
        return {
            "recorder_s": hook_s,
            "perception": getattr(self.perception, "name", type(self.perception).__name__),
            "camera_rate_hz": vc.camera_rate,
            "frames_rendered": frames,
            "frames_evaluated": evaluated,
            "detection_recall": (len(matched_errors) / visible_true) if visible_true else math.nan,
            "tip_error_median_px": float(np.median(matched_errors)) if matched_errors else math.nan,
            "barycenter_error_median_px": float(np.median(centroid_errors)) if centroid_errors else math.nan,
            "perception_latency_ms": 1e3 * vc.latency,
            "perception_compute_ms_median": 1e3 * float(np.median(compute_s)) if compute_s else math.nan,
            "render_ms_median": 1e3 * float(np.median(render_s)) if render_s else math.nan,
            "held_fraction": float(np.mean(ts["held"][:done])) if done else math.nan,
            "tip_hold_s": vc.tracks.hold_s,
            # of the tips the controller saw, the share that were held, not found
            "tips_held_fraction": float(np.sum(ts["tips_held"][:done]))
                                  / max(1, int(np.sum(ts["tips_held"][:done] + ts["detections"][:done]))),
        }
