"""Detection metrics: hand cases and agreement with Ultralytics' ap_per_class."""

import numpy as np
import pytest

from scopepilot.vision.detection import Detection
from scopepilot.vision.evaluation import _match, evaluate_detector, metrics_from_matches
from scopepilot.vision.synthetic import CLASS_NAMES, write_yolo_dataset


def test_perfect_and_half_detections():
    gt = np.array([[0, 0, 10, 10], [20, 20, 40, 40]], float)
    gcls = np.array([0, 1])
    tp = _match(gt.copy(), gcls, np.array([0.9, 0.8]), gt, gcls)
    m = metrics_from_matches(tp, np.array([0.9, 0.8]), gcls, gcls)
    # 0.995, not 1: the 101-point trapezoid loses half a step at recall 1, as in Ultralytics
    assert (m.precision, m.recall, m.map50, m.map50_95) == pytest.approx((1, 1, 0.995, 0.995), abs=1e-3)
    # a box shifted to IoU 1/3 counts as a false positive at 0.5
    shifted = np.array([[5, 0, 15, 10], [20, 20, 40, 40]], float)
    tp = _match(shifted, gcls, np.array([0.9, 0.8]), gt, gcls)
    assert tp[:, 0].tolist() == [False, True]
    m = metrics_from_matches(tp, np.array([0.9, 0.8]), gcls, gcls)
    assert m.map50 == pytest.approx(0.4975, abs=1e-3)
    # the mean hides which class failed: class 0 lost its only box, class 1 kept its own
    assert m.class_map50 == pytest.approx({0: 0.0, 1: 0.995}, abs=1e-3)


def test_agrees_with_ultralytics_ap_per_class():
    metrics = pytest.importorskip("ultralytics.utils.metrics")
    rng = np.random.default_rng(3)
    n = 400
    tp = rng.random((n, 10)) < np.linspace(0.8, 0.2, 10)
    tp = np.cumprod(tp, axis=1).astype(bool)  # a TP at a higher IoU is a TP at the lower ones
    conf = rng.random(n)
    pcls = rng.integers(0, 2, n)
    gcls = rng.integers(0, 2, 300)
    ours = metrics_from_matches(tp, conf, pcls, gcls)
    res = metrics.ap_per_class(tp, conf, pcls, gcls)
    p, r, ap = res[2], res[3], res[5]
    assert ours.map50 == pytest.approx(ap[:, 0].mean(), abs=2e-3)
    assert [ours.class_map50[c] for c in (0, 1)] == pytest.approx(ap[:, 0].tolist(), abs=2e-3)
    assert ours.map50_95 == pytest.approx(ap.mean(), abs=2e-3)
    assert ours.precision == pytest.approx(p.mean(), abs=2e-2)
    assert ours.recall == pytest.approx(r.mean(), abs=2e-2)


class _Truth:
    """Reads labels back as detections: scoring the ground truth must give 1."""

    class_names = CLASS_NAMES

    def __init__(self, truth):
        self.truth = truth

    def detect(self, img):
        return self.truth.pop(0)


def test_evaluate_detector_on_generated_set(tmp_path):
    from scopepilot.vision.synthetic import render_frame

    data = write_yolo_dataset(tmp_path / "d", 1, 4, seed=7)
    truth = [[Detection(*t.box, 1.0, t.class_id, t.class_name) for t in render_frame(7 * 10_000_000 + 1_000_000 + i).instruments]
             for i in range(4)]
    m = evaluate_detector(_Truth(truth), data)
    assert m.n_images == 4 and m.n_labels >= 4
    assert m.map50 == pytest.approx(0.995, abs=1e-3) and m.recall == pytest.approx(1.0, abs=1e-3)
