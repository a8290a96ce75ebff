"""``scopepilot detect-eval`` on a fresh generated set scores a model through the ONNX path."""

import re

import pytest

from typer.testing import CliRunner

from scopepilot.cli import app
from scopepilot.vision import SYNTHETIC_MODEL
from scopepilot.vision.synthetic import write_yolo_dataset


def test_detect_eval_prints_metrics_of_the_synthetic_model(tmp_path):
    data = write_yolo_dataset(tmp_path / "d", 1, 24, seed=42)  # seeds unseen in training
    res = CliRunner().invoke(app, ["detect-eval", "--data", str(data), "--model", str(SYNTHETIC_MODEL)])
    assert res.exit_code == 0, res.output
    nums = [float(x) for x in re.findall(r"│\s+([01]\.\d{3})\s+", res.output)]
    precision, recall, map50, map5095 = nums[:4]
    assert map50 >= 0.8 and recall >= 0.7 and precision >= 0.7 and 0 < map5095 < map50
    # each class's AP is printed, and the headline mAP50 is their mean
    by_class = dict(re.findall(r"(grasper|scissors) ([01]\.\d{3})", res.output))
    assert set(by_class) == {"grasper", "scissors"}
    assert (float(by_class["grasper"]) + float(by_class["scissors"])) / 2 == pytest.approx(map50, abs=1.5e-3)


def test_detect_eval_missing_files(tmp_path):
    res = CliRunner().invoke(app, ["detect-eval", "--data", str(tmp_path / "x.yaml")])
    assert res.exit_code == 2 and "not found" in " ".join(res.output.split())  # rich wraps long paths


def test_detect_eval_decodes_as_the_validator_unless_told_single_label(tmp_path):
    from scopepilot.vision import OnnxDetector
    from scopepilot.vision.evaluation import evaluate_detector

    data = write_yolo_dataset(tmp_path / "d", 1, 24, seed=42)
    for flags, kw in (([], dict(agnostic=False, multi_label=True)), (["--single-label"], dict(agnostic=False)),
                      (["--agnostic"], dict(agnostic=True))):
        res = CliRunner().invoke(app, ["detect-eval", "--data", str(data), "--model", str(SYNTHETIC_MODEL), *flags])
        assert res.exit_code == 0, res.output
        map50 = [float(x) for x in re.findall(r"│\s+([01]\.\d{3})\s+", res.output)][2]
        expected = evaluate_detector(OnnxDetector(SYNTHETIC_MODEL, conf=0.001, iou=0.7, **kw), data).map50
        assert map50 == pytest.approx(expected, abs=6e-4), flags
