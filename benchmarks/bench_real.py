"""Perception speed on real frames: the real-trained default against the earlier one and the render-trained model, in one run.

Per model: detector + Algorithm B + fusion per frame (median and p95, ms) on the v08 frames
of m2cai16 at their own size (706×396), and ``scopepilot track`` end to end (decode →
perception → command → overlay → MP4 + CSV) in frames per second, on a video of those
frames at their own size and on the same frames resized to 640×480: the rate ``track`` prints
for its loop (what a camera stream sees), and beside it the rate with the process start-up
(about a second, a fifth of a 150-frame clip) included. The models run in
turn, twice, so that a change in the machine's load shows as a spread, not as a ratio.
v08 is the held-out video: only its speed is measured here, nothing is tuned on it.

Usage: ``PYTHONPATH=src python benchmarks/bench_real.py [--frames N] [--repeats R] [--compare OLD.onnx]``
"""

from __future__ import annotations

import argparse
import os
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np

DATA = Path(__file__).resolve().parents[2] / "shared" / "data" / "m2cai16-tool-locations" / "JPEGImages"


def _models(compare: list[Path]) -> list[tuple[str, Path]]:
    import scopepilot.vision as vision

    out = []
    real = getattr(vision, "REAL_MODEL", None)
    if real is not None and Path(real).is_file():
        out.append(("real (default)", Path(real)))
    earlier = getattr(vision, "EARLIER_REAL_MODEL", None)
    if earlier is not None and Path(earlier).is_file():
        out.append(("earlier real", Path(earlier)))
    out.extend(("compared", Path(p)) for p in compare)
    out.append(("rendered", vision.SHIPPED_MODEL))
    return out


def _frames(n: int) -> list[np.ndarray]:
    paths = sorted(DATA.glob("v08_*.jpg"))[:n]
    if not paths:
        raise FileNotFoundError(f"no v08 frames in {DATA}")
    return [cv2.imread(str(p)) for p in paths]


def _video(frames: list[np.ndarray], path: Path, size: tuple[int, int] | None = None) -> Path:
    h, w = frames[0].shape[:2]
    size = size or (w, h)
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"mp4v"), 25.0, size)
    for f in frames:
        writer.write(cv2.resize(f, size) if (f.shape[1], f.shape[0]) != size else f)
    writer.release()
    return path


def _per_frame_ms(model: Path, frames: list[np.ndarray]) -> np.ndarray:
    from scopepilot.vision import TipPipeline, load_detector

    pipe = TipPipeline(load_detector(model, threads=2))
    for f in frames[:5]:  # warm-up
        pipe.process(f)
    ms = []
    for f in frames:
        t0 = time.perf_counter()
        pipe.process(f)
        ms.append((time.perf_counter() - t0) * 1e3)
    return np.asarray(ms)


def _track_fps(model: Path, video: Path, n: int) -> tuple[float, float]:
    """``track``'s frames/s including the process start-up, and the rate it prints for its own loop (no start-up)."""
    with tempfile.TemporaryDirectory() as tmp:
        cmd = [sys.executable, "-c", "from scopepilot.cli import main; main()", "track", str(video), "--model", str(model),
               "--out", str(Path(tmp) / "a.mp4"), "--csv", str(Path(tmp) / "t.csv"), "--hold", "0"]
        env = {**os.environ, "PYTHONPATH": str(Path(__file__).resolve().parents[1] / "src")}
        t0 = time.perf_counter()
        done = subprocess.run(cmd, check=True, capture_output=True, text=True, env=env)
        wall = time.perf_counter() - t0
    loop = re.search(r"= ([0-9.]+) frames/s", done.stdout + done.stderr)
    if loop is None:
        raise SystemExit(f"bench_real: track printed no frame rate for {model.name}: {done.stdout[-300:]}")
    return n / wall, float(loop.group(1))


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=150)
    ap.add_argument("--repeats", type=int, default=2)
    ap.add_argument("--compare", type=Path, action="append", default=[],
                    help="another ONNX detector to time beside the defaults (e.g. an earlier default; repeatable)")
    args = ap.parse_args(argv)
    for p in args.compare:
        if not p.is_file():
            ap.error(f"--compare: no such file {p}")
    frames = _frames(args.frames)
    print(f"real frames: {len(frames)} of v08 at {frames[0].shape[1]}x{frames[0].shape[0]}, cpu cores "
          f"{os.cpu_count()}, load average {os.getloadavg()[0]:.2f} (track: the rate it prints for its loop, then the "
          "rate with the process start-up included)")
    with tempfile.TemporaryDirectory() as tmp:
        own = _video(frames, Path(tmp) / "v08.mp4")
        vga = _video(frames, Path(tmp) / "v08_640x480.mp4", (640, 480))
        for rep in range(args.repeats):
            for name, model in _models(args.compare):
                ms = _per_frame_ms(model, frames)
                own_wall, own_loop = _track_fps(model, own, len(frames))
                vga_wall, vga_loop = _track_fps(model, vga, len(frames))
                print(f"[{rep + 1}] {name:15s} {model.name:38s} perception median {np.median(ms):6.2f} ms  "
                      f"p95 {np.percentile(ms, 95):6.2f} ms   track {own_loop:5.1f} frames/s (own size)  "
                      f"{vga_loop:5.1f} frames/s (640x480); with start-up {own_wall:5.1f} / {vga_wall:5.1f}")


if __name__ == "__main__":
    main()
