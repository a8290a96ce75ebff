"""Videos through a detector: parallel workers, progress, cache/resume, local vs Ray."""

from __future__ import annotations

import sys

import numpy as np
import pytest

from clinical_blobs import BlobDetectorFactory
from clinical_labels import write_endovis
from clinical_blobs import VIDEO_LENGTHS
from scopepilot.clinical.engine import EngineConfig, run_units
from scopepilot.clinical.pipeline import run_stats
from scopepilot.clinical.sources import DetectorUnavailable, discover, read_unit
from scopepilot.clinical.statistics import compute_table


class Counting:
    """A ProgressSink that records what it is told."""

    def __init__(self):
        self.total_videos = self.total_frames = None
        self.frames_seen, self.videos = 0, []

    def start(self, n_videos, n_frames):
        self.total_videos, self.total_frames = n_videos, n_frames

    def frames(self, n):
        self.frames_seen += n

    def video_done(self, name, n_frames, cached):
        self.videos.append((name, n_frames, cached))


def test_video_detections_match_truth_with_two_workers(blob_videos):
    root, truth = blob_videos
    units = discover(root, detector_factory=BlobDetectorFactory())
    assert sorted(u.name for u in units) == sorted(VIDEO_LENGTHS)
    progress = Counting()
    result = run_units(units, EngineConfig(workers=2), progress)
    assert not result.failed
    assert progress.total_videos == 3 and progress.total_frames == 90
    assert progress.frames_seen == 90 and len(progress.videos) == 3
    for rec in result.records:
        frames = truth[rec.name]
        assert rec.n_frames == len(frames)
        want = sorted((f, u, v) for f, tips in enumerate(frames) for u, v, _ in tips)
        got = sorted(zip(rec.frame.tolist(), rec.u.tolist(), rec.v.tolist()))
        assert len(got) == len(want)
        np.testing.assert_allclose(np.array(got), np.array(want), atol=0.5)  # MJPG is lossy
        assert rec.frames_by_count.get(0, 0) == sum(1 for t in frames if not t)


def test_cache_resumes_after_a_crash_and_counts_nothing_twice(blob_videos, tmp_path):
    root, _ = blob_videos
    marker = tmp_path / "crash"
    marker.write_text("")
    flaky = BlobDetectorFactory(marker=str(marker), fail_at=35)  # sub/c.avi (40 frames) dies
    out = tmp_path / "run"
    report, table = run_stats(root, out, detector_factory=flaky, config=EngineConfig(workers=2),
                              figures=False)
    assert table is None and list(report.failed) == ["sub/c.avi"]
    assert "simulated crash at frame 35" in report.failed["sub/c.avi"]
    assert len(list((out / "cache").glob("*.npz"))) == 2 and not (out / "table.csv").exists()
    marker.unlink()
    progress = Counting()
    report, table = run_stats(root, out, detector_factory=flaky, config=EngineConfig(workers=2),
                              progress=progress, figures=False)
    assert not report.failed
    assert (report.videos_from_cache, report.videos_computed) == (2, 1)
    assert sorted(c for _, _, c in progress.videos) == [False, True, True]
    assert progress.frames_seen == 90 and report.frames == 90
    fresh = compute_table(run_units(discover(root, detector_factory=BlobDetectorFactory()),
                                    EngineConfig(workers=1)).records)
    assert table.rows == fresh.rows
    assert (out / "table.csv").is_file()


def test_stale_cache_entry_is_recomputed(blob_videos, tmp_path):
    root, _ = blob_videos
    units = discover(root, detector_factory=BlobDetectorFactory())
    cfg = EngineConfig(workers=1, cache_dir=tmp_path / "cache")
    run_units(units, cfg)
    class OtherDetector(BlobDetectorFactory):
        def cache_key(self):
            return "another-model"
    units2 = discover(root, detector_factory=OtherDetector())
    assert run_units(units2, cfg).from_cache == []
    assert sorted(run_units(units2, cfg).from_cache) == sorted(VIDEO_LENGTHS)


def test_default_detector_missing_gives_clear_error(blob_videos, monkeypatch):
    # a checkout without the vision package: None in sys.modules makes the import fail
    monkeypatch.setitem(sys.modules, "scopepilot.vision", None)
    root, _ = blob_videos
    unit = discover(root / "a.avi")[0]
    with pytest.raises(DetectorUnavailable, match="scopepilot.vision.load_detector cannot be imported"):
        read_unit(unit)
    result = run_units([unit], EngineConfig(workers=1))
    assert list(result.failed) == ["a.avi"] and result.bad_input == ["a.avi"]
    assert "run `stats` on labels" in result.failed["a.avi"]


def test_local_and_ray_engines_give_identical_tables(blob_videos, tmp_path):
    import ray  # in the test extra: a missing Ray fails here instead of skipping unseen
    from ray import cloudpickle

    import clinical_blobs
    cloudpickle.register_pickle_by_value(clinical_blobs)  # Ray workers do not see tests/ on sys.path
    root, _ = blob_videos
    labels_dir = tmp_path / "labels"
    labels_dir.mkdir()
    rng = np.random.default_rng(7)
    for i in range(3):  # labels made here, so the test runs without ../shared
        write_endovis(labels_dir / f"seq{i}.json",
                      [[(f"tool{j + 1}", *map(float, rng.uniform([0, 0], [720, 576]))) for j in range(k)]
                       for k in rng.integers(1, 4, size=30)])  # 1..3 tips: every frame labelled
    units = discover(root, detector_factory=BlobDetectorFactory())
    local = run_units(units, EngineConfig(engine="local", workers=2))
    progress = Counting()
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False,
             runtime_env={"env_vars": {"RAY_DEDUP_LOGS": "0"}})
    try:
        remote = run_units(units, EngineConfig(engine="ray", workers=2), progress)
        labels = run_units(discover(labels_dir), EngineConfig(engine="ray", workers=2))
    finally:
        ray.shutdown()
    assert not remote.failed and not labels.failed
    assert progress.frames_seen == 90 and len(progress.videos) == 3
    assert compute_table(remote.records).rows == compute_table(local.records).rows
    local_labels = run_units(discover(labels_dir), EngineConfig(workers=2))
    assert compute_table(labels.records).rows == compute_table(local_labels.records).rows
    assert sum(r.n_frames for r in labels.records) == 90
