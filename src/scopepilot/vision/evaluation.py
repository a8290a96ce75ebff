"""Detection metrics of a detector on a YOLO-format labelled set: precision, recall, mAP50.

Evaluates the inference path ``scopepilot track`` uses (any :class:`Detector`, e.g. the
ONNX backend with its letterbox and NMS), so it needs neither torch nor Ultralytics.
The definitions follow Ultralytics' validator: detections sorted by confidence are
matched greedily to unmatched ground truth of the same class at IoU ≥ threshold; AP is
the area under the monotone precision envelope sampled at 101 recall points; precision
and recall are reported at the confidence that maximizes the mean F1 over classes.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Sequence

import cv2
import numpy as np
import yaml

from scopepilot.vision.detection import Detector
from scopepilot.vision.sources import IMAGE_SUFFIXES

IOU_THRESHOLDS = np.linspace(0.5, 0.95, 10)


@dataclass(frozen=True)
class DetectionMetrics:
    """Mean over classes (classes without ground truth are skipped)."""

    precision: float
    recall: float
    map50: float
    map50_95: float
    n_images: int
    n_labels: int
    #: AP at IoU 0.5 of each class with ground truth (class id → AP); ``map50`` is their mean
    class_map50: dict[int, float] = field(default_factory=dict)

    def as_dict(self) -> dict[str, float]:
        return {"precision": self.precision, "recall": self.recall, "mAP50": self.map50, "mAP50-95": self.map50_95}


def _iou_matrix(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """IoU between xyxy boxes ``a (N, 4)`` and ``b (M, 4)``."""
    if len(a) == 0 or len(b) == 0:
        return np.zeros((len(a), len(b)))
    lt = np.maximum(a[:, None, :2], b[None, :, :2])
    rb = np.minimum(a[:, None, 2:], b[None, :, 2:])
    inter = np.prod(np.clip(rb - lt, 0, None), axis=2)
    area_a = np.prod(a[:, 2:] - a[:, :2], axis=1)
    area_b = np.prod(b[:, 2:] - b[:, :2], axis=1)
    return inter / (area_a[:, None] + area_b[None, :] - inter + 1e-12)


def _match(pred_xyxy, pred_cls, pred_conf, gt_xyxy, gt_cls) -> np.ndarray:
    """True-positive flags ``(N_pred, 10)`` for the IoU thresholds 0.5:0.95."""
    tp = np.zeros((len(pred_xyxy), len(IOU_THRESHOLDS)), bool)
    if len(pred_xyxy) == 0 or len(gt_xyxy) == 0:
        return tp
    iou = _iou_matrix(pred_xyxy, gt_xyxy) * (pred_cls[:, None] == gt_cls[None, :])
    order = np.argsort(-pred_conf, kind="stable")
    for j, thr in enumerate(IOU_THRESHOLDS):
        used = np.zeros(len(gt_xyxy), bool)
        for i in order:
            cand = np.where((iou[i] >= thr) & ~used)[0]
            if len(cand):
                k = cand[np.argmax(iou[i, cand])]
                used[k] = True
                tp[i, j] = True
    return tp


def average_precision(recall: np.ndarray, precision: np.ndarray) -> float:
    """Area under the precision envelope, 101-point interpolation (COCO, Ultralytics)."""
    # precision falls to 0 just after the last reached recall (no credit beyond it)
    mrec = np.concatenate(([0.0], recall, [recall[-1] if len(recall) else 1.0], [1.0]))
    mpre = np.concatenate(([1.0], precision, [0.0], [0.0]))
    mpre = np.flip(np.maximum.accumulate(np.flip(mpre)))
    x = np.linspace(0, 1, 101)
    trapezoid = getattr(np, "trapezoid", None) or np.trapz  # numpy < 2 names it trapz
    return float(trapezoid(np.interp(x, mrec, mpre), x))


def metrics_from_matches(tp: np.ndarray, conf: np.ndarray, pred_cls: np.ndarray, gt_cls: np.ndarray,
                         n_images: int = 0) -> DetectionMetrics:
    """Precision, recall, mAP50 and mAP50-95 from per-detection TP flags."""
    order = np.argsort(-conf, kind="stable")
    tp, conf, pred_cls = tp[order], conf[order], pred_cls[order]
    classes = np.unique(gt_cls)
    grid = np.linspace(0, 1, 1000)
    aps, p_curves, r_curves = [], [], []
    for c in classes:
        sel = pred_cls == c
        n_gt = int(np.sum(gt_cls == c))
        if not np.any(sel):
            aps.append(np.zeros(len(IOU_THRESHOLDS)))
            p_curves.append(np.zeros_like(grid))
            r_curves.append(np.zeros_like(grid))
            continue
        ctp = np.cumsum(tp[sel], axis=0)
        cfp = np.cumsum(~tp[sel], axis=0)
        rec = ctp / (n_gt + 1e-16)
        prec = ctp / (ctp + cfp)
        aps.append(np.array([average_precision(rec[:, j], prec[:, j]) for j in range(len(IOU_THRESHOLDS))]))
        # P and R as functions of the confidence threshold (at IoU 0.5), for the max-F1 point
        cs = -conf[sel]
        r_curves.append(np.interp(-grid, cs, rec[:, 0], left=0))
        p_curves.append(np.interp(-grid, cs, prec[:, 0], left=1))
    if not len(classes):
        return DetectionMetrics(0.0, 0.0, 0.0, 0.0, n_images, 0)
    ap = np.array(aps)
    p, r = np.array(p_curves), np.array(r_curves)
    f1 = (2 * p * r / (p + r + 1e-16)).mean(axis=0)
    best = int(np.argmax(f1))
    return DetectionMetrics(float(p[:, best].mean()), float(r[:, best].mean()), float(ap[:, 0].mean()),
                            float(ap.mean()), n_images, int(len(gt_cls)),
                            {int(c): float(a) for c, a in zip(classes, ap[:, 0])})


def split_images(data_yaml: Path, split: str) -> list[Path]:
    """The image files of one split of an Ultralytics data.yaml, sorted."""
    cfg = yaml.safe_load(data_yaml.read_text())
    root = Path(cfg.get("path") or data_yaml.parent)
    if not root.is_absolute():
        root = (data_yaml.parent / root).resolve()
    entry = cfg.get(split)
    if entry is None:
        raise ValueError(f"data file '{data_yaml}' has no '{split}' split")
    folders = [root / e for e in ([entry] if isinstance(entry, str) else entry)]
    files = sorted(p for f in folders for p in f.rglob("*") if p.suffix.lower() in IMAGE_SUFFIXES)
    if not files:
        raise ValueError(f"no images under {[str(f) for f in folders]} (split '{split}' of '{data_yaml}')")
    return files


def _label_path(img: Path) -> Path:
    parts = list(img.parts)
    idx = len(parts) - 1 - parts[::-1].index("images")  # Ultralytics: .../images/... → .../labels/...
    parts[idx] = "labels"
    return Path(*parts).with_suffix(".txt")


def evaluate_detector(detector: Detector, data_yaml: str | Path, split: str = "val",
                      on_image: Callable[[int, int], None] | None = None, max_images: int | None = None) -> DetectionMetrics:
    """Run ``detector`` over a split of a YOLO data set and score it.

    The detector's own confidence threshold applies; use a low one (e.g. 0.001) for mAP.
    """
    files = split_images(Path(data_yaml), split)[:max_images]
    tps, confs, pcls, gcls = [], [], [], []
    for n, f in enumerate(files):
        img = cv2.imread(str(f), cv2.IMREAD_COLOR)
        if img is None:
            raise ValueError(f"image '{f}' could not be read")
        h, w = img.shape[:2]
        lab = _label_path(f)
        rows = np.loadtxt(lab, ndmin=2) if lab.is_file() and lab.stat().st_size else np.zeros((0, 5))
        gt_c = rows[:, 0].astype(int)
        cx, cy, bw, bh = rows[:, 1] * w, rows[:, 2] * h, rows[:, 3] * w, rows[:, 4] * h
        gt = np.stack([cx - bw / 2, cy - bh / 2, cx + bw / 2, cy + bh / 2], axis=1)
        dets = detector.detect(img)
        pb = np.array([d.xyxy for d in dets]).reshape(-1, 4)
        pc = np.array([d.class_id for d in dets], int)
        pf = np.array([d.confidence for d in dets], float)
        tps.append(_match(pb, pc, pf, gt, gt_c))
        confs.append(pf)
        pcls.append(pc)
        gcls.append(gt_c)
        if on_image is not None:
            on_image(n + 1, len(files))
    return metrics_from_matches(np.concatenate(tps), np.concatenate(confs), np.concatenate(pcls),
                                np.concatenate(gcls), len(files))


def class_names_match(detector: Detector, data_yaml: str | Path) -> Sequence[str] | None:
    """The data set's class names when they differ from the detector's, else ``None``."""
    names = yaml.safe_load(Path(data_yaml).read_text()).get("names", {})
    names = [names[k] for k in sorted(names)] if isinstance(names, dict) else list(names)
    return None if list(names) == list(detector.class_names) else names
