"""A truncated video is counted as far as it decodes and flagged, in the report, on stdout and in the cache."""

from __future__ import annotations

import json
import shutil

import cv2
from typer.testing import CliRunner

from clinical_blobs import BlobDetectorFactory
from scopepilot.cli import app
from scopepilot.clinical.engine import EngineConfig
from scopepilot.clinical.pipeline import run_stats


def _decodable(path) -> int:
    cap = cv2.VideoCapture(str(path))
    n = 0
    while cap.read()[0]:
        n += 1
    cap.release()
    return n


def _source(blob_videos, tmp_path):
    """a.avi (20 frames, whole) and cut.avi: the 40-frame c.avi cut in half."""
    root, _ = blob_videos
    src = tmp_path / "src"
    src.mkdir()
    shutil.copy(root / "a.avi", src / "a.avi")
    data = (root / "sub" / "c.avi").read_bytes()
    (src / "cut.avi").write_bytes(data[: len(data) // 2])
    decoded = _decodable(src / "cut.avi")
    assert 0 < decoded < 40
    return src, decoded


def test_truncated_video_is_flagged_and_the_mark_survives_the_cache(blob_videos, tmp_path):
    src, decoded = _source(blob_videos, tmp_path)
    out = tmp_path / "run"
    report, table = run_stats(src, out, detector_factory=BlobDetectorFactory(), config=EngineConfig(workers=1),
                              figures=False)
    assert table is not None and report.status == "partial"
    assert list(report.partial) == ["cut.avi"]
    assert f"decoded {decoded} of the 40 frames" in report.partial["cut.avi"]
    assert report.frames == 20 + decoded
    assert "cut.avi: truncated or corrupt" in (out / "table.md").read_text()
    again, _ = run_stats(src, out, detector_factory=BlobDetectorFactory(), config=EngineConfig(workers=1),
                         figures=False)
    assert again.videos_from_cache == 2  # nothing to gain from decoding it again ...
    assert again.partial == report.partial and again.status == "partial"  # ... but it stays flagged


def test_stats_cli_prints_the_truncation(blob_videos, tmp_path):
    src, decoded = _source(blob_videos, tmp_path)
    out = tmp_path / "run"
    # the blob videos are generated discs, which the render-trained detector finds (the real-trained default does not)
    res = CliRunner().invoke(app, ["stats", str(src), "--out", str(out), "--workers", "1", "--no-figures",
                                   "--model", "rendered"])
    assert res.exit_code == 0, res.output
    assert (f"warning: cut.avi: truncated or corrupt: decoded {decoded} of the 40 frames its container "
            "declares") in res.stdout
    saved = json.loads((out / "report.json").read_text())
    assert saved["status"] == "partial" and "cut.avi" in saved["partial"]
