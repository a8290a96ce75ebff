"""YOLO label folders and `scopepilot track` CSVs as SOURCE; kind detection and errors."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from scopepilot.clinical.sources import SourceError, discover, read_unit


def _yolo_dataset(root):
    (root / "labels" / "seq1").mkdir(parents=True)
    (root / "images" / "seq1").mkdir(parents=True)
    (root / "data.yaml").write_text("names: [grasper, hook]\n")
    cv2.imwrite(str(root / "images" / "seq1" / "f_0001.png"), np.zeros((100, 200, 3), np.uint8))
    (root / "labels" / "seq1" / "f_0001.txt").write_text("1 0.5 0.5 0.1 0.1\n0 0.75 0.25 0.1 0.1\n")
    (root / "labels" / "seq1" / "f_0002.txt").write_text("")  # a frame with no instrument
    (root / "labels" / "seq1" / "f_0003.txt").write_text("0 0.0 1.0 0.1 0.2 0.9\n")


def test_yolo_box_centres_size_from_images_names_from_yaml(tmp_path):
    _yolo_dataset(tmp_path)
    (unit,) = discover(tmp_path / "labels")
    assert unit.kind == "yolo" and unit.frames_hint == 3
    rec = read_unit(unit)
    assert (rec.width, rec.height) == (200, 100)
    assert rec.class_names == ["grasper", "hook"]
    np.testing.assert_allclose(rec.u, [100, 150, 0])
    np.testing.assert_allclose(rec.v, [50, 25, 100])
    assert list(rec.class_labels()) == ["hook", "grasper", "grasper"]
    assert rec.frames_by_count == {2: 1, 0: 1, 1: 1}
    np.testing.assert_allclose(rec.distances_px(), [0, 55.9016994, 111.8033989])


def test_yolo_size_flag_overrides_and_errors(tmp_path):
    _yolo_dataset(tmp_path)
    rec = read_unit(discover(tmp_path / "labels", width=400, height=200)[0])
    assert (rec.width, rec.height) == (400, 200) and rec.u[0] == 200
    (tmp_path / "labels" / "seq1" / "f_0004.txt").write_text("0 120 40 10 10\n")
    with pytest.raises(SourceError, match=r"f_0004.txt, line 1: cx, cy must be normalized"):
        read_unit(discover(tmp_path / "labels", "yolo")[0])
    bare = tmp_path / "bare"
    bare.mkdir()
    (bare / "a.txt").write_text("0 0.5 0.5 0.1 0.1\n")
    with pytest.raises(SourceError, match="pass --width and --height"):
        read_unit(discover(bare)[0])
    with pytest.raises(SourceError, match="give both or neither"):
        discover(bare, width=100)


TRACK = """frame,time_s,n_tips,tip_index,class_id,class_name,confidence,u_px,v_px,quality
0,0.00,2,0,0,grasper,0.9,320,240,ok
0,0.00,2,1,1,hook,0.8,420,240,ok
1,0.04,0,,,,,,,
2,0.08,1,0,1,hook,0.7,320,340,ok
"""


def test_track_csv_long_format_counts_empty_frames(tmp_path):
    (tmp_path / "run.csv").write_text(TRACK)
    with pytest.raises(SourceError, match="pass --width and --height"):
        discover(tmp_path / "run.csv")
    (unit,) = discover(tmp_path / "run.csv", width=640, height=480)
    rec = read_unit(unit)
    assert rec.frames_by_count == {2: 1, 0: 1, 1: 1}
    assert list(rec.class_labels()) == ["grasper", "hook", "hook"]
    np.testing.assert_allclose(rec.distances_px(), [0, 100, 100])
    assert list(rec.n_in_frame) == [2, 2, 1]


def test_track_csv_bad_schema_is_named(tmp_path):
    (tmp_path / "run.csv").write_text("frame,x,y\n0,1,2\n")
    with pytest.raises(SourceError, match="missing column.*u_px, v_px"):
        read_unit(discover(tmp_path / "run.csv", width=640, height=480)[0])


def test_kind_detection_and_unknown_kind(tmp_path):
    (tmp_path / "a.json").write_text("[]")
    (tmp_path / "b.csv").write_text(TRACK)
    with pytest.raises(SourceError, match=r"several kinds \(endovis, track\); pass --kind"):
        discover(tmp_path)
    with pytest.raises(SourceError, match="--kind: unknown kind 'labels'; valid choices: auto"):
        discover(tmp_path, "labels")
    with pytest.raises(SourceError, match="no such file"):
        discover(tmp_path / "nope")
    (tmp_path / "c.xyz").write_text("")
    with pytest.raises(SourceError, match="pass --kind"):
        discover(tmp_path / "c.xyz")
    (tmp_path / "bad.json").write_text("{not json")
    with pytest.raises(SourceError, match="bad.json: not valid JSON"):
        discover(tmp_path / "bad.json")
