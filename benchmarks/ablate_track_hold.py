"""The tip tracks' effect on ``scopepilot track`` (docs/perception.md, "scopepilot track").

Renders a clip of a scenario (IV-D by default: three instruments, 6 s at 30 frames/s) from
a lens that sweeps slowly about the RCM (±6°, one period), with glints and sensor noise,
writes it as an MP4 (what a user hands to ``track``), then runs the track loop on it with
the shipped detector twice: each frame alone (``hold_s = 0``, ``merge_px = 0``, the seed)
and with the default tip tracks. For each it prints how far the tracking point moves per
second, how many frame-to-frame jumps exceed 10 px, and its median distance from the mean
of the true in-image tips (projected), against the same figures of that true mean.

Usage: ``python benchmarks/ablate_track_hold.py [SCENARIO] [MODEL.onnx]``
"""

from __future__ import annotations

import math
import sys
from pathlib import Path

import numpy as np

OUT = Path(__file__).resolve().parents[1] / "runs" / "track_hold"
FPS = 30.0
SECONDS = 6.0


def render_clip(scenario_name: str) -> tuple[Path, np.ndarray]:
    """The clip (MP4) and the true tips' image positions per frame (F, N, 2), NaN off-image."""
    import cv2

    from scopepilot.render.optics import OpticsConfig, apply_optics
    from scopepilot.render.renderer import EndoscopeRenderer
    from scopepilot.render.scene import EndoscopeScene
    from scopepilot.sim.scenario import builtin_scenario

    sc = builtin_scenario(scenario_name)
    cam = sc.camera.pinhole()
    geo = sc.geometry()
    start = geo.lens_state(sc.initial_flange_pose.matrix())
    rcm = np.asarray(sc.rcm, float)
    optics = OpticsConfig(specular=True, noise=True, noise_sigma=2.0)
    rng = np.random.default_rng(0)
    scene = EndoscopeScene(sc)
    OUT.mkdir(parents=True, exist_ok=True)
    clip = OUT / f"{sc.name}.mp4"
    writer = cv2.VideoWriter(str(clip), cv2.VideoWriter_fourcc(*"mp4v"), FPS, (cam.width, cam.height))
    truth = []
    with EndoscopeRenderer(scene, cam) as renderer:
        for k in range(int(SECONDS * FPS)):
            t = k / FPS
            a = math.radians(6.0) * math.sin(2 * math.pi * t / SECONDS)  # a slow sweep about x
            Rx = np.array([[1, 0, 0], [0, math.cos(a), -math.sin(a)], [0, math.sin(a), math.cos(a)]])
            T = geo.lens_state(geo.flange_pose(rcm + Rx @ (start.p_cam - rcm), start.psi)).base_T_cam
            tips = np.stack([inst.trajectory.positions(np.array([t]))[0] for inst in sc.instruments])
            scene.pose(T, tips, t)
            frame = renderer.render()
            writer.write(apply_optics(frame.bgr, frame.depth, optics, rng, camera=cam, tissue=frame.instrument < 0))
            cam_p = (tips - T[:3, 3]) @ T[:3, :3]
            uv = cam.project(cam_p)
            inside = (cam_p[:, 2] > 0) & (uv[:, 0] >= 0) & (uv[:, 0] < cam.width) & (uv[:, 1] >= 0) & (uv[:, 1] < cam.height)
            truth.append(np.where(inside[:, None], uv, np.nan))
    writer.release()
    return clip, np.array(truth)


def path_figures(points: np.ndarray, truth_mean: np.ndarray) -> dict[str, float]:
    """px/s travelled, jumps over 10 px, median distance from the true mean (frames with both)."""
    ok = np.all(np.isfinite(points), axis=1)
    steps = np.linalg.norm(np.diff(points, axis=0), axis=1)
    steps = steps[np.isfinite(steps)]
    both = ok & np.all(np.isfinite(truth_mean), axis=1)
    return {"path_px_per_s": float(steps.sum() / SECONDS), "jumps_over_10px": int((steps > 10).sum()),
            "median_px_from_truth": float(np.median(np.linalg.norm(points[both] - truth_mean[both], axis=1))),
            "frames_with_point": int(ok.sum())}


def main(scenario: str = "IV-D", model: str | None = None) -> dict:
    import csv

    from scopepilot.control.space_vector import SpaceVectorParams
    from scopepilot.vision import TipPipeline, load_detector
    from scopepilot.vision.sources import open_source
    from scopepilot.vision.tip_tracks import TipTrackConfig, TipTracks
    from scopepilot.vision.tracker import run_track

    clip, truth = render_clip(scenario)
    truth_mean = np.nanmean(truth, axis=1)  # all-NaN rows warn and stay NaN
    rows = {"true tips (projected mean)": path_figures(truth_mean, truth_mean)}
    variants = {"each frame alone (seed)": TipTrackConfig(hold_s=0.0, merge_px=0.0), "tip tracks (default)": TipTrackConfig()}
    pipeline = TipPipeline(load_detector(model))  # stateless: one for both runs
    for name, cfg in variants.items():
        out = OUT / f"{scenario}-{'seed' if cfg.hold_s == 0 else 'tracks'}.csv"
        run_track(open_source(str(clip)), pipeline, out, None, SpaceVectorParams(), math.radians(70.0), tracks=TipTracks(cfg))
        point = np.full((len(truth), 2), np.nan)
        with out.open() as fh:
            for r in csv.DictReader(fh):
                if r["track_u_px"]:
                    point[int(r["frame"])] = (float(r["track_u_px"]), float(r["track_v_px"]))
        rows[name] = path_figures(point, truth_mean)
    keys = ("path_px_per_s", "jumps_over_10px", "median_px_from_truth", "frames_with_point")
    print(f"{scenario}, {len(truth)} frames: " + " ".join(f"{k:>22s}" for k in keys))
    for name, fig in rows.items():
        print(f"  {name:30s} " + " ".join(f"{fig[k]:22.2f}" for k in keys))
    return rows


if __name__ == "__main__":
    main(*(sys.argv[1:3]))
