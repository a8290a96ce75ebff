"""``detect-eval``'s mAP on rendered frames is the one Ultralytics' validator gives for the same ONNX file."""

import tempfile
from pathlib import Path

import pytest

from scopepilot.render.dataset import DatasetConfig, render_dataset
from scopepilot.sim.scenario import load_scenario
from scopepilot.vision import SHIPPED_MODEL, OnnxDetector
from scopepilot.vision.evaluation import evaluate_detector

HO3 = Path(__file__).resolve().parents[2] / "benchmarks" / "scenarios" / "HO-3.yaml"


def test_multi_label_map_agrees_with_ultralytics_validator(tmp_path):
    ul = pytest.importorskip("ultralytics")
    render_dataset(load_scenario(HO3), tmp_path, DatasetConfig(frames=40, seed=5, val_fraction=0.95))
    data = tmp_path / "data.yaml"
    det = OnnxDetector(SHIPPED_MODEL, conf=0.001, iou=0.7, agnostic=False, multi_label=True)
    ours = evaluate_detector(det, data)
    res = ul.YOLO(str(SHIPPED_MODEL), task="detect").val(
        data=str(data), imgsz=list(det.input_hw), batch=1, conf=0.001, iou=0.7,
        rect=False, device="cpu", plots=False, verbose=False, workers=0, project=tempfile.mkdtemp())
    p, r, map50, map5095 = res.box.mean_results()
    assert ours.map50 == pytest.approx(map50, abs=0.01)
    assert ours.map50_95 == pytest.approx(map5095, abs=0.01)
    for c, ap in zip(res.box.ap_class_index, res.box.ap50):
        assert ours.class_map50[int(c)] == pytest.approx(ap, abs=0.02)
