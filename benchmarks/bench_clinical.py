"""Speed of ``scopepilot stats``: frames/s on label data and on video, and 1 → 2 local workers.

Run: ``PYTHONPATH=src python benchmarks/bench_clinical.py`` (``make bench`` runs every
``benchmarks/bench_*.py``). Prints one line per figure. The video figures use the
default detector (``scopepilot.vision.load_detector``) when it is importable; otherwise
they say so and use the threshold+contour blob detector of the tests on synthetic
640×480 MJPG videos, which measures the pipeline (decode, detect, pool, cache) rather
than a neural network.
"""

from __future__ import annotations

import os
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path[:0] = [str(REPO / "src"), str(REPO / "tests" / "clinical")]

from scopepilot.clinical.engine import EngineConfig, run_units  # noqa: E402
from scopepilot.clinical.sources import DefaultDetectorFactory, SourceError, discover  # noqa: E402
from scopepilot.clinical.statistics import compute_table  # noqa: E402

ENDOVIS = REPO / ".." / "shared" / "data" / "endovis15-pose"
N_VIDEOS, N_FRAMES, SIZE = 4, 150, (640, 480)


def _timed(fn, repeat: int) -> float:
    best = float("inf")
    for _ in range(repeat):
        t = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t)
    return best


def bench_labels() -> None:
    if not ENDOVIS.is_dir():
        print(f"labels: skipped, EndoVis'15 labels not at {ENDOVIS.resolve()}")
        return
    units = discover(ENDOVIS)
    frames = sum(u.frames_hint for u in units)

    def stage():
        compute_table(run_units(units, EngineConfig(workers=1)).records)

    t = _timed(stage, 5)
    print(f"labels (EndoVis'15 train, {len(units)} JSON, {frames} labelled frames, 1 worker): "
          f"{frames / t:,.0f} frames/s ({t * 1e3:.1f} ms, best of 5; read + Table I)")


def _video_factory():
    try:
        DefaultDetectorFactory()()
        return DefaultDetectorFactory(), "default detector (scopepilot.vision)"
    except SourceError as e:
        from clinical_blobs import BlobDetectorFactory
        print(f"video: default detector not available here ({str(e).split(';')[0]})")
        return BlobDetectorFactory(), "blob detector of the tests (default detector unavailable)"


def bench_video() -> None:
    from clinical_blobs import blob_positions, write_video
    factory, label = _video_factory()
    with tempfile.TemporaryDirectory() as tmp:
        for i in range(N_VIDEOS):
            write_video(Path(tmp) / f"v{i}.avi", blob_positions(N_FRAMES, i, *SIZE), *SIZE)
        units = discover(tmp, detector_factory=factory)
        frames = N_VIDEOS * N_FRAMES
        times = {}
        for name, cfg in (("1 worker, in process", EngineConfig(workers=1)),
                          ("1 worker, process pool", EngineConfig(workers=1, in_process=False)),
                          ("2 workers, process pool", EngineConfig(workers=2))):
            def stage(cfg=cfg):
                result = run_units(units, cfg)
                assert not result.failed, result.failed
                compute_table(result.records)
            times[name] = _timed(stage, 3)
            print(f"video ({N_VIDEOS} x {N_FRAMES} frames {SIZE[0]}x{SIZE[1]} MJPG, {label}), "
                  f"{name}: {frames / times[name]:,.0f} frames/s ({times[name]:.2f} s, best of 3)")
        a, p1, b = times.values()
        print(f"speed-up 1 -> 2 local workers: x{a / b:.2f} against in-process, x{p1 / b:.2f} "
              f"against a pool of 1 (machine has {os.cpu_count()} cores, shared; pool start-up "
              f"included; load average {os.getloadavg()[0]:.1f})")


def main() -> None:
    bench_labels()
    bench_video()


if __name__ == "__main__":
    main()
