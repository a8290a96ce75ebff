"""The per-video cache is reused only for the same result: every input that changes it is in the key."""

from __future__ import annotations

import math
import os
import shutil

import cv2
import numpy as np
import pytest

from clinical_labels import write_endovis, write_yolo
from scopepilot.clinical.engine import EngineConfig
from scopepilot.clinical.pipeline import run_stats
from scopepilot.clinical.sources import DefaultDetectorFactory

ONE = EngineConfig(workers=1)


def _run(source, out, **kw):
    return run_stats(source, out, config=ONE, figures=False, **kw)


def test_renamed_classes_are_recomputed_not_served_stale(tmp_path):
    labels = write_yolo(tmp_path / "data", ["grasper", "hook"])
    out = tmp_path / "run"
    _, first = _run(labels, out)
    assert first.instruments("Cumulative case") == ["grasper", "hook", "Total"]
    (tmp_path / "data" / "data.yaml").write_text("names: [scissors, needle]\n")  # beside, not in, the folder
    report, table = _run(labels, out)
    assert report.videos_from_cache == 0
    assert table.instruments("Cumulative case") == ["scissors", "needle", "Total"]


def test_a_new_image_size_is_recomputed_not_served_stale(tmp_path):
    labels = write_yolo(tmp_path / "data", ["grasper", "hook"], size=(200, 100))
    out = tmp_path / "run"
    _, first = _run(labels, out)
    cv2.imwrite(str(tmp_path / "data" / "images" / "seq1" / "f_0001.png"), np.zeros((200, 400, 3), np.uint8))
    report, table = _run(labels, out)
    assert report.videos_from_cache == 0
    assert (table.width, table.height) == (400, 200)
    # the same normalized boxes are twice as far from the centre of a twice-as-large image
    total = lambda t: t.row("Cumulative case", "Total", "px")  # noqa: E731
    assert total(table).p98 == pytest.approx(2 * total(first).p98)
    assert report.advice.half_diagonal_px == pytest.approx(math.hypot(200, 100))


def test_size_flags_are_part_of_the_key(tmp_path):
    labels = write_endovis(tmp_path / "seq.json", [[("tool1", 460.0, 288.0)]])
    out = tmp_path / "run"
    _, first = _run(labels, out)
    report, table = _run(labels, out, width=920, height=576)  # centre moves 100 px right: the tip is on it
    assert report.videos_from_cache == 0
    assert first.row("Cumulative case", "Total", "px").p50 == pytest.approx(100.0)
    assert table.row("Cumulative case", "Total", "px").p50 == pytest.approx(0.0)


def test_edited_labels_with_the_same_size_and_mtime_are_recomputed(tmp_path):
    # e.g. a restore from backup or `rsync -t`: size and modification time say nothing changed
    labels = write_endovis(tmp_path / "seq.json", [[("tool1", 460.0, 288.0)]])
    st = labels.stat()
    out = tmp_path / "run"
    _run(labels, out)
    labels.write_text(labels.read_text().replace("460.0", "560.0"))
    os.utime(labels, ns=(st.st_atime_ns, st.st_mtime_ns))
    assert labels.stat().st_size == st.st_size
    report, table = _run(labels, out)
    assert report.videos_from_cache == 0
    assert table.row("Cumulative case", "Total", "px").p50 == pytest.approx(200.0)


def test_detector_key_follows_model_content_and_thresholds(tmp_path):
    from scopepilot.vision import SHIPPED_MODEL

    model = tmp_path / "m.onnx"
    shutil.copy(SHIPPED_MODEL, model)
    key = DefaultDetectorFactory(str(model)).cache_key()
    assert DefaultDetectorFactory(str(model), conf=0.5).cache_key() != key
    assert DefaultDetectorFactory(str(model), iou=0.5).cache_key() != key
    assert DefaultDetectorFactory(str(model), threads=2).cache_key() == key  # speed, not detections
    st = model.stat()
    data = bytearray(model.read_bytes())
    data[-1] ^= 1
    model.write_bytes(bytes(data))
    os.utime(model, ns=(st.st_atime_ns, st.st_mtime_ns))
    assert DefaultDetectorFactory(str(model)).cache_key() != key
    # no --model: the key is the shipped file's content, so an upgraded model is recomputed
    from scopepilot.vision import REAL_MODEL

    assert DefaultDetectorFactory(None).cache_key() == DefaultDetectorFactory(str(REAL_MODEL)).cache_key()
    assert DefaultDetectorFactory(None).cache_key() != DefaultDetectorFactory(str(SHIPPED_MODEL)).cache_key()
