"""Run the perception pipeline over a frame source with the space-vector law in open loop.

This is the engine of ``scopepilot track``: it reads frames, localizes tips (detector →
Algorithm B → Eq. 14), carries them between frames (:mod:`scopepilot.vision.tip_tracks`:
a tip the detector misses is held a moment, a tip found twice counts once, as in the
closed loop through the rendered view), computes the lens velocity the camera would be
commanded (``scopepilot.control.space_vector``), draws the overlay, and writes one CSV row
per tip per frame, flushed as it goes. A frame that cannot be read or processed becomes
an empty row with its reason in ``status``; nothing computed before is lost.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Callable, Literal

import cv2
import numpy as np

from scopepilot.camera.pinhole import PinholeCamera
from scopepilot.control.space_vector import SpaceVectorParams, image_tracking_velocity, tracking_weights
from scopepilot.vision.detection import FrameError
from scopepilot.vision.fusion import TrackingPoint
from scopepilot.vision.overlay import draw_overlay
from scopepilot.vision.pipeline import FrameResult, TipPipeline
from scopepilot.vision.sources import FrameSource
from scopepilot.vision.tip_tracks import TipTracks
from scopepilot.vision.track_csv import FrameCommand, TrackCsvWriter


@dataclass
class TrackSummary:
    """Counts and timing of a ``track`` run."""

    frames: int = 0
    frames_with_tips: int = 0
    frames_with_held: int = 0
    bad_frames: int = 0
    rows: int = 0
    wall_s: float = 0.0
    notes: list[str] = field(default_factory=list)

    @property
    def fps(self) -> float:
        return self.frames / self.wall_s if self.wall_s > 0 else 0.0


def carry_tips(result: FrameResult, tracks: TipTracks, t: float) -> FrameResult:
    """Pass the frame's weighted tips through ``tracks``; Eq. 14 over the tips they return ([R]).

    Only the tips Eq. 14 counts (weight > 0) enter the tracks, with their weight as
    confidence, so that a held tip keeps the weight it had when last found, and the
    tracking point stays ``Σ w_k s_k / Σ w_k``, now over the found and held tips. With
    ``hold_s = 0`` and ``merge_px = 0`` the tracking point is the seed's.
    """
    tp = result.tracking_point
    used = [k for k, w in enumerate(tp.weights) if w > 0] if tp is not None else []
    uv = np.array([[result.tips[k].u, result.tips[k].v] for k in used], dtype=float).reshape(-1, 2)
    weights = np.array([tp.weights[k] for k in used], dtype=float)
    tracked = tracks.update(t, uv, weights)
    if tracked.count == 0:
        return replace(result, tracking_point=None, tracked=tracked)
    u, v = tracked.confidence @ tracked.uv / tracked.confidence.sum()
    return replace(result, tracking_point=TrackingPoint(float(u), float(v), tp.weights), tracked=tracked)


def command_for(result: FrameResult, camera: PinholeCamera, params: SpaceVectorParams,
                mode: Literal["fused", "tips"] = "fused") -> FrameCommand:
    """Open-loop lens velocity for one frame.

    ``fused`` (seed 000): ``v = V_s(d) n`` of the Eq. 14 tracking point. ``tips`` (seed 001
    E.1): ``Σ γ_i V_s(d_i) n_i`` over the tips, γ from ``params.weighting`` with the
    fusion weights as priorities. No tracking point → ``v_track = 0``.
    """
    tp = result.tracking_point
    if tp is None:
        return FrameCommand(np.zeros(3), None)
    d = float(math.hypot(tp.u - camera.u0, tp.v - camera.v0))
    if mode == "fused":
        v = image_tracking_velocity(camera, np.array([[tp.u, tp.v]]), np.array([1.0]), params)
    else:
        used = [(t, w) for t, w in zip(result.tips, tp.weights) if w > 0]
        uv = np.array([[t.u, t.v] for t, _ in used])
        gamma = tracking_weights(np.array([w for _, w in used]), None, len(used), params.weighting)
        v = image_tracking_velocity(camera, uv, gamma, params)
    return FrameCommand(np.asarray(v, dtype=float), d)


def run_track(
    source: FrameSource,
    pipeline: TipPipeline,
    csv_path: str | Path,
    out_video: str | Path | None,
    params: SpaceVectorParams,
    hfov_rad: float,
    mode: Literal["fused", "tips"] = "fused",
    on_frame: Callable[[int], None] | None = None,
    clock: Callable[[], float] | None = None,
    tracks: TipTracks | None = None,
) -> TrackSummary:
    """Process every frame of ``source``; see the module docstring.

    Parameters
    ----------
    source : FrameSource
    pipeline : TipPipeline
    csv_path : path
        Long-format CSV (:mod:`scopepilot.vision.track_csv`).
    out_video : path, optional
        Annotated video (mp4v); skipped when ``None``. Released in every case, a
        ``KeyboardInterrupt`` included, so that the file is a playable video of the frames
        written.
    params : SpaceVectorParams
        Speed profile (r, R, V_max, K) and weighting.
    hfov_rad : float
        Horizontal field of view (rad) of the camera, for the bearings; in (0, π).
    mode : {"fused", "tips"}
    on_frame : callable, optional
        Called with the frame index after each frame (progress bar).
    clock : callable, optional
        Wall clock for ``wall_s`` (default ``time.perf_counter``).
    tracks : TipTracks, optional
        Carries the tips between frames (:func:`carry_tips`), timed by the source's
        ``time_s``; ``None``: each frame alone, as in the seed. An unreadable frame counts
        as a frame with no tip found.
    """
    if not (math.isfinite(hfov_rad) and 0.0 < hfov_rad < math.pi):  # tan(hfov/2) must be finite and > 0
        source.close()
        raise ValueError(f"hfov_rad must be a finite angle in (0, pi) rad, got {hfov_rad}")
    clock = clock or time.perf_counter
    summary = TrackSummary()
    writer: cv2.VideoWriter | None = None
    writer_size: tuple[int, int] | None = None
    camera: PinholeCamera | None = None
    csv_w = TrackCsvWriter(csv_path)
    prof = params.profile
    t0 = clock()
    try:
        for index, time_s, frame, note in source:
            summary.frames += 1
            result: FrameResult | None = None
            command: FrameCommand | None = None
            status = "ok"
            try:
                if frame is None:
                    raise FrameError(note or "frame could not be read")
                h, w = frame.shape[:2] if frame.ndim >= 2 else (0, 0)
                if camera is None or (camera.width, camera.height) != (w, h):
                    camera = PinholeCamera.from_hfov(w, h, hfov_rad) if w > 0 and h > 0 else camera
                    csv_w.principal_point = (camera.u0, camera.v0) if camera else None
                result = pipeline.process(frame)
                if tracks is not None:
                    result = carry_tips(result, tracks, time_s)
                command = command_for(result, camera, params, mode)
            except (FrameError, cv2.error) as exc:
                summary.bad_frames += 1
                status = f"bad_frame: {exc}".replace("\n", " ")
                result, command = None, None
                if tracks is not None:  # nothing was found in this frame: the tracks age
                    tracks.update(time_s, np.zeros((0, 2)), np.zeros(0))
            csv_w.write_frame(index, time_s, result, command, status)
            if result is not None and result.tips:
                summary.frames_with_tips += 1
            if result is not None and result.tracked is not None and result.tracked.held:
                summary.frames_with_held += 1
            if out_video is not None and result is not None and camera is not None:
                if writer is None:
                    Path(out_video).parent.mkdir(parents=True, exist_ok=True)
                    writer_size = (camera.width, camera.height)
                    writer = cv2.VideoWriter(str(out_video), cv2.VideoWriter_fourcc(*"mp4v"), source.fps, writer_size)
                    if not writer.isOpened():
                        raise RuntimeError(f"annotated video '{out_video}' could not be opened for writing")
                if (camera.width, camera.height) == writer_size:  # a video has one size; other frames are skipped
                    writer.write(draw_overlay(frame.copy(), camera, result, command, prof.r_px, prof.R_px, prof.v_max))
            if on_frame is not None:
                on_frame(index)
    finally:
        # the writer first: only release() writes the MP4's index, without which no player opens
        # the file, whereas the CSV is already flushed row by row
        if writer is not None:
            writer.release()
        summary.wall_s = clock() - t0
        summary.rows = csv_w.rows
        csv_w.close()
        source.close()
    return summary
