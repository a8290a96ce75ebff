"""A detector file carries its Algorithm B setting and NMS IoU; the pipeline uses them unless the user gives their own."""

import shutil

import numpy as np
import pytest

from scopepilot.vision import SYNTHETIC_MODEL, AlgorithmBConfig, PerceptionConfig, TipPipeline, load_detector
from scopepilot.vision.model_settings import (DEFAULT_NMS_IOU, algorithm_b_of, detector_nms_iou, nms_iou_of, write_algorithm_b,
                                              write_nms_iou)


@pytest.fixture()
def real_style_model(tmp_path):
    pytest.importorskip("onnx")
    path = tmp_path / "m.onnx"
    shutil.copyfile(SYNTHETIC_MODEL, path)
    write_algorithm_b(path, AlgorithmBConfig.real())
    return path


def test_the_model_setting_is_used_when_the_configuration_gives_none(real_style_model):
    det = load_detector(real_style_model)
    assert TipPipeline(det).algorithm_b == AlgorithmBConfig.real()
    assert TipPipeline(det, PerceptionConfig()).algorithm_b == AlgorithmBConfig.real()
    own = AlgorithmBConfig(tr_min=90)
    assert TipPipeline(det, PerceptionConfig(algorithm_b=own)).algorithm_b == own  # the user's wins


def test_a_model_without_a_setting_runs_the_seeds():
    assert TipPipeline(load_detector(SYNTHETIC_MODEL)).algorithm_b == AlgorithmBConfig()
    assert algorithm_b_of({}) is None


def test_writing_keeps_the_other_metadata(real_style_model):
    import onnx

    keys = {p.key for p in onnx.load(str(real_style_model)).metadata_props}
    assert {"names", "stride", "scopepilot_algorithm_b"} <= keys
    write_algorithm_b(real_style_model, AlgorithmBConfig.rendered())  # replaced, not duplicated
    props = [p for p in onnx.load(str(real_style_model)).metadata_props if p.key == "scopepilot_algorithm_b"]
    assert len(props) == 1 and algorithm_b_of({p.key: p.value for p in props}) == AlgorithmBConfig.rendered()


def _export(tmp_path, *options) -> tuple[int, str]:
    """``scopepilot export`` of a stand-in .pt with ``options``: its exit code and output on one line."""
    from typer.testing import CliRunner

    from scopepilot.cli import app

    weights = tmp_path / "w.pt"
    weights.write_bytes(b"x")  # the options are checked before the weights are read
    res = CliRunner().invoke(app, ["export", str(weights), "--imgsz", "320", "--out", str(tmp_path / "o.onnx"), *options])
    return res.exit_code, " ".join(res.output.split())


def test_export_refuses_an_unknown_setting_name(tmp_path):
    code, out = _export(tmp_path, "--algorithm-b", "shiny")
    assert code == 2 and "--algorithm-b: must be one of seed, rendered, real or a .yaml file" in out


# --- the NMS IoU the file carries ------------------------------------------------------------------------------


@pytest.fixture()
def carrying_model(tmp_path):
    pytest.importorskip("onnx")
    path = tmp_path / "n.onnx"
    shutil.copyfile(SYNTHETIC_MODEL, path)
    write_nms_iou(path, 0.5)
    return path


def _two_boxes_of_iou_0_6(n_classes: int):
    """Raw head output (4 + C, 2): two boxes of IoU 0.6 (cx, cy, w, h in input px), both confident."""
    raw = np.zeros((4 + n_classes, 2), np.float32)
    raw[:4, 0] = [100, 100, 50, 40]
    raw[:4, 1] = [110, 100, 50, 40]  # shifted 10 px: intersection 40x40 of 2000+2000 -> 1600/2400 = 0.667
    raw[4, :] = [0.9, 0.8]
    return raw


def test_the_nms_iou_the_file_carries_is_the_default_and_a_given_one_wins(carrying_model):
    assert load_detector(carrying_model).iou == 0.5
    assert load_detector(carrying_model, iou=0.75).iou == 0.75
    assert load_detector(SYNTHETIC_MODEL).iou == DEFAULT_NMS_IOU == 0.7
    assert detector_nms_iou(load_detector(carrying_model)) == 0.5 and detector_nms_iou(load_detector(SYNTHETIC_MODEL)) is None


def test_the_carried_threshold_suppresses_a_near_duplicate_that_0_7_keeps(carrying_model):
    det = load_detector(carrying_model, conf=0.25)
    raw = _two_boxes_of_iou_0_6(len(det.class_names))
    args = (1.0, 1.0), (0.0, 0.0), (640, 640)
    assert len(det.decode(raw, *args)) == 1  # IoU 0.667 > 0.5: one box
    assert len(load_detector(SYNTHETIC_MODEL, conf=0.25).decode(raw, *args)) == 2  # below 0.7: both stay


@pytest.mark.parametrize("stored", ["nan", "1.5", "0", "half"])
def test_a_bad_stored_threshold_is_one_load_error_naming_the_key(carrying_model, stored):
    from scopepilot.vision import ModelLoadError
    from scopepilot.vision.model_settings import NMS_IOU_KEY, write_metadata_entry

    write_metadata_entry(carrying_model, NMS_IOU_KEY, stored)
    with pytest.raises(ModelLoadError, match=r"scopepilot_nms_iou: the NMS IoU must be a number in \(0, 1\]"):
        load_detector(carrying_model)


@pytest.mark.parametrize("bad", [0.0, 1.01, float("nan"), float("inf")])
def test_writing_refuses_a_threshold_outside_0_1(carrying_model, bad):
    with pytest.raises(ValueError, match=r"must be a number in \(0, 1\]"):
        write_nms_iou(carrying_model, bad)


def test_the_threshold_is_written_beside_the_other_entries(carrying_model):
    import onnx

    keys = {p.key: p.value for p in onnx.load(str(carrying_model)).metadata_props}
    assert nms_iou_of(keys) == 0.5 and "names" in keys


def test_export_refuses_a_nan_threshold(tmp_path):
    code, out = _export(tmp_path, "--nms-iou", "nan")
    assert code == 2 and "Invalid value for '--nms-iou'" in out


def _rendered_frames(tmp_path, seed: int):
    """Four rendered frames of three instruments each, as a folder for ``track``."""
    import cv2

    from scopepilot.vision.synthetic import render_frame

    frames = tmp_path / "frames"
    frames.mkdir()
    for i in range(4):
        cv2.imwrite(str(frames / f"f{i}.png"), render_frame(seed + i, n_instruments=3).image)
    return frames


def _track_csv(frames, model, *extra) -> str:
    """The CSV ``track --hold 0`` writes for ``frames`` with ``model`` and ``extra`` options."""
    from typer.testing import CliRunner

    from scopepilot.cli import app

    out = frames.parent / f"{len(list(frames.parent.glob('*.csv')))}.csv"
    res = CliRunner().invoke(app, ["track", str(frames), "--hold", "0", "--csv", str(out), "--model", str(model), *extra])
    assert res.exit_code == 0, res.output
    return out.read_text()


def test_track_runs_the_carried_threshold_unless_iou_is_given(carrying_model, tmp_path):
    frames = _rendered_frames(tmp_path, 8_100_000)

    def csv(model, *extra):
        return _track_csv(frames, model, *extra)

    carried, plain = csv(carrying_model), csv(SYNTHETIC_MODEL)
    assert carried != plain  # these frames hold near-duplicate boxes that 0.7 keeps and 0.5 suppresses
    assert carried == csv(SYNTHETIC_MODEL, "--iou", "0.5")
    assert csv(carrying_model, "--iou", "0.7") == plain


def test_the_shipped_real_files_carry_the_setting_their_card_documents():
    import yaml

    from scopepilot.vision import REAL_FLOAT_MODEL, REAL_MODEL

    documented = REAL_MODEL.with_name("scopepilot-lite0-real-algorithm-b.yaml")
    setting = AlgorithmBConfig.model_validate(yaml.safe_load(documented.read_text())["perception"]["algorithm_b"])
    assert setting == AlgorithmBConfig.real().model_copy(update={"keep_conf": 0.6})
    for path in (REAL_MODEL, REAL_FLOAT_MODEL):
        det = load_detector(path)
        assert TipPipeline(det).algorithm_b == setting and det.iou == 0.5 and det.score == "any", path


def test_export_reads_a_setting_from_a_yaml_file_and_names_its_flaws(tmp_path):
    from scopepilot.cli.export import _algorithm_b
    from scopepilot.vision import REAL_MODEL

    documented = REAL_MODEL.with_name("scopepilot-lite0-real-algorithm-b.yaml")
    assert _algorithm_b(str(documented)).keep_conf == 0.6
    bad = tmp_path / "bad.yaml"
    bad.write_text("perception:\n  algorithm_b:\n    keep_conf: 2\n")
    empty = tmp_path / "empty.yaml"
    empty.write_text("tracks:\n  hold_s: 0\n")
    for path, message in ((bad, "perception.algorithm_b.keep_conf"), (empty, "no perception.algorithm_b section"),
                          (tmp_path / "none.yaml", "no such file")):
        code, out = _export(tmp_path, "--algorithm-b", str(path))
        assert code == 2 and f"--algorithm-b {path}: {message}" in out and "Traceback" not in out, out


# --- the box score the file carries ----------------------------------------------------------------------------


def _one_box_split_between_two_classes(n_classes: int):
    """Raw head output (4 + C, 1): one box whose evidence is split, 0.2 for class 0 and 0.15 for class 1."""
    raw = np.zeros((4 + n_classes, 1), np.float32)
    raw[:4, 0] = [100, 100, 50, 40]
    raw[4, 0], raw[5, 0] = 0.2, 0.15
    return raw


def test_the_any_score_keeps_a_box_whose_classes_share_the_evidence():
    det = load_detector(SYNTHETIC_MODEL, conf=0.25)
    assert det.score == "max" and len(det.decode(_one_box_split_between_two_classes(len(det.class_names)),
                                                 (1.0, 1.0), (0.0, 0.0), (640, 640))) == 0  # 0.2 < 0.25
    det = load_detector(SYNTHETIC_MODEL, conf=0.25, score="any")
    (box,) = det.decode(_one_box_split_between_two_classes(len(det.class_names)), (1.0, 1.0), (0.0, 0.0), (640, 640))
    assert box.confidence == pytest.approx(1 - 0.8 * 0.85, abs=1e-6)  # 0.32: some instrument is there
    assert box.class_id == 0  # the class reported stays the best one


def test_the_any_score_of_a_single_class_is_its_score():
    det = load_detector(SYNTHETIC_MODEL, conf=0.25, score="any")
    raw = _two_boxes_of_iou_0_6(len(det.class_names))
    assert [round(d.confidence, 6) for d in det.decode(raw, (1.0, 1.0), (0.0, 0.0), (640, 640))] == [0.9, 0.8]


def test_the_score_the_file_carries_is_the_default_and_a_given_one_wins(carrying_model):
    from scopepilot.vision.model_settings import detector_score, write_score

    assert load_detector(carrying_model).score == "max" and detector_score(load_detector(carrying_model)) is None
    write_score(carrying_model, "any")
    assert load_detector(carrying_model).score == "any" and load_detector(carrying_model, score="max").score == "max"
    assert load_detector(carrying_model).iou == 0.5  # the other entries stay


def test_a_bad_score_is_one_error_naming_where(carrying_model):
    from scopepilot.vision import ModelLoadError
    from scopepilot.vision.model_settings import SCORE_KEY, write_metadata_entry, write_score

    with pytest.raises(ValueError, match="onnx detector: the box score must be one of max, any, got 'mean'"):
        load_detector(carrying_model, score="mean")
    with pytest.raises(ValueError, match="box score: the box score must be one of max, any"):
        write_score(carrying_model, "sum")
    write_metadata_entry(carrying_model, SCORE_KEY, "sum")
    with pytest.raises(ModelLoadError, match="metadata scopepilot_score: the box score must be one of max, any, got 'sum'"):
        load_detector(carrying_model)
    code, out = _export(carrying_model.parent, "--score", "mean")
    assert code == 2 and "--score: must be one of max, any, got 'mean'" in out and "Traceback" not in out


def test_track_and_detect_eval_refuse_an_unknown_score_in_one_line(tmp_path):
    from typer.testing import CliRunner

    from scopepilot.cli import app

    for argv in (["track", str(tmp_path), "--score", "mean"],
                 ["detect-eval", "--data", str(tmp_path / "d.yaml"), "--score", "mean"]):
        res = CliRunner().invoke(app, argv)
        out = " ".join(res.output.split())
        assert res.exit_code == 2 and "--score: must be one of max, any, got 'mean'" in out and "Traceback" not in out, out


def test_track_runs_the_carried_score_unless_score_is_given(carrying_model, tmp_path):
    from scopepilot.vision.model_settings import write_score

    frames = _rendered_frames(tmp_path, 8_200_000)

    def csv(model, *extra):
        return _track_csv(frames, model, "--conf", "0.5", *extra)

    plain = csv(carrying_model)
    write_score(carrying_model, "any")
    carried = csv(carrying_model)
    assert carried == csv(carrying_model, "--score", "any") and csv(carrying_model, "--score", "max") == plain
    assert carried != plain  # the synthetic model's three classes share some boxes' evidence
