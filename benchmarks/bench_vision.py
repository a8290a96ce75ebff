"""Perception speed: per-frame latency of detector + Algorithm B + fusion at 640×480, and
frames per second of ``scopepilot track`` end to end (decode → perception → command →
overlay → mp4 + CSV), on this machine's CPU.

Usage: ``PYTHONPATH=src python benchmarks/bench_vision.py [--frames N] [--model M.onnx]``
"""

from __future__ import annotations

import argparse
import math
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np


def _frames(n: int) -> list[np.ndarray]:
    from scopepilot.vision.synthetic import render_frame

    return [render_frame(9_000_000 + i).image for i in range(n)]


def _stats(ms: list[float]) -> str:
    a = np.asarray(ms)
    return f"median {np.median(a):6.2f} ms   p95 {np.percentile(a, 95):6.2f} ms   mean {a.mean():6.2f} ms"


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=200)
    ap.add_argument("--model", type=Path, default=None)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--repeats", type=int, default=3, help="runs of the track loop")
    ap.add_argument("--spin", action="store_true", help="busy-waiting ONNX Runtime threads")
    args = ap.parse_args(argv)

    from scopepilot.control.space_vector import SpaceVectorParams
    from scopepilot.vision import TipPipeline, load_detector
    from scopepilot.vision.algorithm_b import locate_tip
    from scopepilot.vision.fusion import fuse
    from scopepilot.vision.sources import open_source
    from scopepilot.vision.tracker import run_track

    det = load_detector(args.model, threads=args.threads, spin=args.spin)
    pipe = TipPipeline(det)
    frames = _frames(min(args.frames, 60))
    print(f"model {det.model_path.name}  input {det.input_hw[1]}x{det.input_hw[0]}  threads {args.threads}  "
          f"spin {args.spin}  cpu cores {os.cpu_count()}  frames 640x480  load average {os.getloadavg()[0]:.2f} "
          "(other processes on a shared machine slow every figure)")
    for f in frames[:10]:  # warm-up
        pipe.process(f)
    t_det, t_alg, t_all = [], [], []
    n_tips = 0
    for i in range(args.frames):
        f = frames[i % len(frames)]
        t0 = time.perf_counter()
        dets = det.detect(f)
        t1 = time.perf_counter()
        tips = [locate_tip(f, d) for d in dets]
        fuse(tips)
        t2 = time.perf_counter()
        t_det.append(1e3 * (t1 - t0))
        t_alg.append(1e3 * (t2 - t1))
        t_all.append(1e3 * (t2 - t0))
        n_tips += len(tips)
    print(f"detector                      {_stats(t_det)}")
    print(f"Algorithm B + fusion          {_stats(t_alg)}   ({n_tips / args.frames:.2f} tips/frame)")
    print(f"detector + Algorithm B + Eq14 {_stats(t_all)}   -> {1e3 / np.median(t_all):.1f} frames/s")

    with tempfile.TemporaryDirectory() as tmp:
        vid = Path(tmp) / "in.mp4"
        w = cv2.VideoWriter(str(vid), cv2.VideoWriter_fourcc(*"mp4v"), 30.0, (640, 480))
        for i in range(args.frames):
            w.write(frames[i % len(frames)])
        w.release()
        fps = []
        for _ in range(args.repeats):
            s = run_track(open_source(str(vid)), pipe, Path(tmp) / "t.csv", Path(tmp) / "a.mp4",
                          SpaceVectorParams(), math.radians(70))
            fps.append(s.fps)
        print(f"track loop (decode+perception+command+overlay+mp4+csv), {s.frames} frames x {args.repeats}: "
              f"median {np.median(fps):.1f} frames/s, min {min(fps):.1f}, max {max(fps):.1f}")
        cmd = [sys.executable, "-c", "from scopepilot.cli import main; main()", "track", str(vid),
               "--out", str(Path(tmp) / "b.mp4"), "--csv", str(Path(tmp) / "b.csv")]
        if args.model:
            cmd += ["--model", str(args.model)]
        cmd += ["--threads", str(args.threads)] + (["--spin"] if args.spin else [])
        t0 = time.perf_counter()
        subprocess.run(cmd, check=True, capture_output=True, env={**os.environ, "PYTHONPATH": "src"})
        wall = time.perf_counter() - t0
        print(f"`scopepilot track` process incl. start-up: {args.frames} frames in {wall:.2f} s "
              f"= {args.frames / wall:.1f} frames/s")


if __name__ == "__main__":
    main()
