"""Rendering speed: frames per second of the endoscope view at 640×480 (colour + depth +
segmentation, and each pass alone), and the real-time factor of ``simulate --vision``.

The vision loop runs with the shipped detector (the system) and with the mask perception
(segmentation of the render, no network) in the same run, on the default
``VisionLoopConfig`` (30 Hz camera, truth scored every 3rd frame), without a recorder.

Usage: ``PYTHONPATH=src python benchmarks/bench_render.py [--frames N] [--duration S] [--model M.onnx]``
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=120)
    ap.add_argument("--duration", type=float, default=4.0, help="simulated seconds of the vision loop")
    ap.add_argument("--model", default=None, help="detector ONNX file for the vision loop (default: the shipped one)")
    args = ap.parse_args(argv)

    from scopepilot.render.gl import GL_BACKEND
    from scopepilot.render.renderer import EndoscopeRenderer
    from scopepilot.render.scene import EndoscopeScene
    from scopepilot.sim.scenario import builtin_scenario
    from scopepilot.sim.vision_loop import VisionLoopSimulator, make_perception

    sc = builtin_scenario("IV-D")
    geo = sc.geometry()
    T = geo.lens_state(sc.initial_flange_pose.matrix()).base_T_cam
    scene = EndoscopeScene(sc)
    times = np.arange(args.frames) / 30.0
    tips = np.stack([inst.trajectory.positions(times) for inst in sc.instruments], axis=1)
    print(f"bench_render: IV-D scene, 640x480, MUJOCO_GL={GL_BACKEND}, {args.frames} frames")
    with EndoscopeRenderer(scene) as r:
        scene.pose(T, tips[0], 0.0)
        r.render()  # warm-up (shader compilation, texture upload)
        for label, colour in (("colour + depth + segmentation", True), ("depth + segmentation", False)):
            t0 = time.perf_counter()
            for k in range(args.frames):
                scene.pose(T, tips[k], times[k])
                r.render(color=colour)
            dt = time.perf_counter() - t0
            print(f"  {label:32s} {args.frames / dt:6.1f} frames/s   ({1e3 * dt / args.frames:.1f} ms/frame)")
        rr = r._r
        t0 = time.perf_counter()
        for k in range(args.frames):
            scene.pose(T, tips[k], times[k])
            rr.update_scene(scene.data, camera=scene.camera_id)
            r._set_frustum()
            rr.render()
        dt = time.perf_counter() - t0
        print(f"  {'colour only':32s} {args.frames / dt:6.1f} frames/s   ({1e3 * dt / args.frames:.1f} ms/frame)")

    short = type(sc).model_validate({**sc.model_dump(), "duration": args.duration})
    for perception in ("detector", "mask"):
        m = VisionLoopSimulator(short, make_perception(perception, args.model if perception == "detector" else None)).run().metrics
        which = perception if perception == "mask" else f"detector {Path(args.model).name if args.model else 'shipped'}"
        print(f"  vision loop ({which}, 30 Hz camera, {args.duration:.0f} s of IV-D): real-time factor "
              f"{m['realtime_factor']:.2f} (render {m['render_ms_median']:.1f} ms, perception "
              f"{m['perception_compute_ms_median']:.1f} ms per frame; inside R {m['inside_R_fraction']:.3f}, "
              f"recall {m['detection_recall']:.3f}, Algorithm B error {m['barycenter_error_median_px']:.1f} px)")


if __name__ == "__main__":
    main()
