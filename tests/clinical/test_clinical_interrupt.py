"""Ctrl-C / SIGTERM: the workers are gone at once, finished videos stay cached, the run is marked interrupted."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from clinical_blobs import BlobDetector, blob_positions, write_video
from scopepilot.clinical.engine import EngineConfig, RunInterrupted, run_units
from scopepilot.clinical.pipeline import run_stats
from scopepilot.clinical.sources import discover

GONE_WITHIN_S = 5.0


class _Interrupting(BlobDetector):
    """Raises KeyboardInterrupt on its first frame, as Ctrl-C does in the middle of a video."""

    def detect(self, image_bgr):
        raise KeyboardInterrupt


def test_interrupt_in_process_keeps_finished_videos_and_marks_the_report(tmp_path):
    src = tmp_path / "src"
    src.mkdir()
    write_video(src / "a.avi", blob_positions(5, 0))
    write_video(src / "b.avi", blob_positions(5, 1))

    class Factory:  # in process, one call per video: a.avi runs, then b.avi is "Ctrl-C'd"
        calls, interrupt = 0, True

        def cache_key(self):
            return "blob-then-interrupt"

        def __call__(self):
            Factory.calls += 1
            return _Interrupting() if Factory.interrupt and Factory.calls > 1 else BlobDetector()

    out = tmp_path / "run"
    with pytest.raises(RunInterrupted) as stop:
        run_stats(src, out, detector_factory=Factory(), config=EngineConfig(workers=1), figures=False)
    assert stop.value.result.computed == ["a.avi"] and stop.value.result.pending == ["b.avi"]
    report = json.loads((out / "report.json").read_text())
    assert report["status"] == "interrupted" and report["pending"] == ["b.avi"]
    assert not (out / "table.csv").exists()
    Factory.interrupt = False  # the rerun resumes: a.avi from the cache, b.avi computed
    resumed = run_units(discover(src, detector_factory=Factory()),
                        EngineConfig(workers=1, cache_dir=out / "cache"))
    assert resumed.from_cache == ["a.avi"] and resumed.computed == ["b.avi"]


def _children(pid: int) -> set[int]:
    """Every live descendant of ``pid`` (Linux /proc)."""
    parents = {}
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        parents[int(stat.parent.name)] = int(fields[1])
    found, frontier = set(), {pid}
    while frontier:
        frontier = {p for p, pp in parents.items() if pp in frontier} - found
        found |= frontier
    return found


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"  # a zombie has exited; only its parent's wait is missing


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")
def test_sigterm_stops_stats_and_its_workers_at_once(tmp_path):
    src = tmp_path / "videos"
    src.mkdir()
    write_video(src / "a_short.avi", blob_positions(5, 0))
    for i in (1, 2):  # ~1500 frames through the shipped detector: tens of seconds each
        write_video(src / f"b_long{i}.avi", blob_positions(1500, i))
    out = tmp_path / "run"
    proc = subprocess.Popen([sys.executable, "-c", "from scopepilot.cli import main; main()", "stats",
                             str(src), "--out", str(out), "--workers", "2", "--no-figures"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 120
        while not list((out / "cache").glob("a_short*.npz")):
            assert proc.poll() is None, proc.communicate()
            assert time.monotonic() < deadline, "the short video never finished"
            time.sleep(0.2)
        workers = _children(proc.pid)
        assert workers, "stats runs its videos in worker processes"
        proc.send_signal(signal.SIGTERM)
        _, stderr = proc.communicate(timeout=GONE_WITHIN_S)
    finally:
        if proc.poll() is None:
            proc.kill()
    deadline = time.monotonic() + GONE_WITHIN_S
    while any(map(_alive, workers)) and time.monotonic() < deadline:
        time.sleep(0.1)
    assert not [p for p in workers if _alive(p)], "worker processes outlived stats"
    assert proc.returncode == 130
    assert "interrupted: 1 of 3 video(s) finished" in stderr and "rerun the same command" in stderr
    report = json.loads((out / "report.json").read_text())
    assert report["status"] == "interrupted"
    assert report["pending"] == ["b_long1.avi", "b_long2.avi"]
    assert [p.name.split("-")[0] for p in (out / "cache").glob("*.npz")] == ["a_short.avi"]
    assert not list((out / "cache").glob("*.part"))  # no half-written cache entry
