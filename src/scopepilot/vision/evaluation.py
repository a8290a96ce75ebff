"""Detection metrics of a detector on a YOLO-format labelled set: precision, recall, mAP50.

Evaluates the inference path ``scopepilot track`` uses (any :class:`Detector`, e.g. the
ONNX backend with its letterbox and NMS), so it needs neither torch nor Ultralytics.
The definitions follow Ultralytics' validator: detections sorted by confidence are
matched greedily to unmatched ground truth of the same class at IoU ≥ threshold; AP is
the area under the monotone precision envelope sampled at 101 recall points; precision
and recall are reported at the confidence that maximizes the mean F1 over classes.
:func:`evaluate_class_agnostic` scores the same way with every class but the excluded
ones made one ("instrument"), for detectors whose class is secondary to finding the tool.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Collection, Iterator, Sequence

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
    """Precision, recall, mAP50 and mAP50-95 from per-detection TP flags.

    ``tp`` is ``(N, 10)`` for the IoU thresholds 0.5:0.95, or ``(N, 1)`` for IoU 0.5 alone
    (then mAP50-95 is mAP50).
    """
    order = np.argsort(-conf, kind="stable")
    tp, conf, pred_cls = tp[order], conf[order], pred_cls[order]
    classes = np.unique(gt_cls)
    grid = np.linspace(0, 1, 1000)
    aps, p_curves, r_curves = [], [], []
    for c in classes:
        sel = pred_cls == c
        n_gt = int(np.sum(gt_cls == c))
        if not np.any(sel):
            aps.append(np.zeros(tp.shape[1]))
            p_curves.append(np.zeros_like(grid))
            r_curves.append(np.zeros_like(grid))
            continue
        ctp = np.cumsum(tp[sel], axis=0)
        cfp = np.cumsum(~tp[sel], axis=0)
        rec = ctp / (n_gt + 1e-16)
        prec = ctp / (ctp + cfp)
        aps.append(np.array([average_precision(rec[:, j], prec[:, j]) for j in range(tp.shape[1])]))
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


def read_yolo_labels(image: Path, width: int, height: int) -> tuple[np.ndarray, np.ndarray]:
    """Class ids ``(M,)`` and boxes ``(M, 4)`` xyxy (px) of one image's YOLO label file.

    The rows ``cls cx cy w h`` are normalised to this image's own ``width`` × ``height`` (px);
    a missing or empty label file is an image without objects.
    """
    lab = _label_path(image)
    rows = np.loadtxt(lab, ndmin=2) if lab.is_file() and lab.stat().st_size else np.zeros((0, 5))
    cx, cy, bw, bh = rows[:, 1] * width, rows[:, 2] * height, rows[:, 3] * width, rows[:, 4] * height
    return rows[:, 0].astype(int), np.stack([cx - bw / 2, cy - bh / 2, cx + bw / 2, cy + bh / 2], axis=1)


def read_image(image: Path) -> np.ndarray:
    """A BGR frame, as ``track`` reads a folder's images.

    Raises
    ------
    ValueError
        When the file cannot be decoded.
    """
    img = cv2.imread(str(image), cv2.IMREAD_COLOR)
    if img is None:
        raise ValueError(f"image '{image}' could not be read")
    return img


def _detected_images(detector: Detector, files: Sequence[Path], on_image: Callable[[int, int], None] | None
                     ) -> Iterator[tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]]:
    """Per image: ground-truth classes and xyxy boxes, then predicted xyxy boxes, classes, confidences."""
    for n, f in enumerate(files):
        img = read_image(f)
        gt_c, gt = read_yolo_labels(f, img.shape[1], img.shape[0])
        dets = detector.detect(img)
        pb = np.array([d.xyxy for d in dets]).reshape(-1, 4)
        pc = np.array([d.class_id for d in dets], int)
        pf = np.array([d.confidence for d in dets], float)
        yield gt_c, gt, pb, pc, pf
        if on_image is not None:
            on_image(n + 1, len(files))


@dataclass(frozen=True)
class FrameMatches:
    """One image's detections matched to its ground truth: the unit the metrics sum over.

    Keeping the images apart lets :mod:`scopepilot.vision.bootstrap` resample them.
    """

    #: ``(N, 10)`` true-positive flags of the detections at the IoU thresholds 0.5:0.95
    tp: np.ndarray
    #: ``(N,)`` the detections' confidences and classes
    conf: np.ndarray
    pred_cls: np.ndarray
    #: ``(M,)`` the classes of the image's ground-truth boxes
    gt_cls: np.ndarray


def metrics_of_frames(frames: Sequence[FrameMatches]) -> DetectionMetrics:
    """Precision, recall, mAP50 and mAP50-95 over ``frames``, as one pool of detections."""
    if not frames:
        return DetectionMetrics(0.0, 0.0, 0.0, 0.0, 0, 0)
    return metrics_from_matches(np.concatenate([f.tp for f in frames]), np.concatenate([f.conf for f in frames]),
                                np.concatenate([f.pred_cls for f in frames]), np.concatenate([f.gt_cls for f in frames]),
                                len(frames))


def detector_matches(detector: Detector, data_yaml: str | Path, split: str = "val",
                     on_image: Callable[[int, int], None] | None = None, max_images: int | None = None
                     ) -> list[FrameMatches]:
    """Each image of a split with ``detector``'s detections matched class by class (file order)."""
    files = split_images(Path(data_yaml), split)[:max_images]
    return [FrameMatches(_match(pb, pc, pf, gt, gt_c), pf, pc, gt_c)
            for gt_c, gt, pb, pc, pf in _detected_images(detector, files, on_image)]


def evaluate_detector(detector: Detector, data_yaml: str | Path, split: str = "val",
                      on_image: Callable[[int, int], None] | None = None, max_images: int | None = None) -> DetectionMetrics:
    """Run ``detector`` over a split of a YOLO data set and score it.

    The detector's own confidence threshold applies; use a low one (e.g. 0.001) for mAP.
    """
    return metrics_of_frames(detector_matches(detector, data_yaml, split, on_image, max_images))


def class_agnostic_matches(detector: Detector, data_yaml: str | Path, split: str = "val",
                           exclude_classes: Collection[str] = (), on_image: Callable[[int, int], None] | None = None,
                           max_images: int | None = None) -> list[FrameMatches]:
    """Each image of a split with every class but ``exclude_classes`` made class 0, then matched.

    See :func:`evaluate_class_agnostic` for the definition.
    """
    files = split_images(Path(data_yaml), split)[:max_images]
    excluded = {name.casefold() for name in exclude_classes}
    data_names = data_class_names(data_yaml)
    model_names = list(detector.class_names)

    def kept(ids: np.ndarray, names: Sequence[str]) -> np.ndarray:
        # an id without a name (names shorter than the ids used) is kept: it is no excluded class
        return np.array([not (i < len(names) and names[i].casefold() in excluded) for i in ids], bool).reshape(-1)

    out = []
    for gt_c, gt, pb, pc, pf in _detected_images(detector, files, on_image):
        gt = gt[kept(gt_c, data_names)]
        keep = kept(pc, model_names)
        pb, pf = pb[keep], pf[keep]
        zeros = np.zeros(len(pb), int)
        out.append(FrameMatches(_match(pb, zeros, pf, gt, np.zeros(len(gt), int)), pf, zeros, np.zeros(len(gt), int)))
    return out


def evaluate_class_agnostic(detector: Detector, data_yaml: str | Path, split: str = "val",
                            exclude_classes: Collection[str] = (), on_image: Callable[[int, int], None] | None = None,
                            max_images: int | None = None) -> DetectionMetrics:
    """Score ``detector`` with every class but ``exclude_classes`` taken as one class.

    A box of any kept class matches a ground-truth box of any kept class (IoU and AP as
    :func:`evaluate_detector`): the figure of a detector whose job is to find the
    instruments, whatever it names them. Excluded classes (by name, case-insensitive) are
    dropped from both sides: the data set's boxes by the data file's ``names``, the
    detections by their ``class_name``, so a kept-but-not-instrument class (e.g.
    ``SpecimenBag``) is neither missed nor a false positive. Use a detector with
    class-agnostic NMS (one box per object): class-wise NMS would leave one box per class
    on an instrument, and all but one would be false positives here. The result's only
    class is 0; ``class_map50`` is ``{0: map50}``.
    """
    return metrics_of_frames(class_agnostic_matches(detector, data_yaml, split, exclude_classes, on_image, max_images))


def data_class_names(data_yaml: str | Path) -> list[str]:
    """The ``names`` of an Ultralytics data.yaml as a list indexed by class id.

    A mapping with gaps in its ids (a class dropped without renumbering) keeps every name at
    its id; a missing id is named by its number.
    """
    names = yaml.safe_load(Path(data_yaml).read_text()).get("names", {})
    if not isinstance(names, dict):
        return [str(n) for n in names]
    by_id = {int(k): str(v) for k, v in names.items()}
    return [by_id.get(i, str(i)) for i in range(max(by_id, default=-1) + 1)]


def class_names_match(detector: Detector, data_yaml: str | Path) -> Sequence[str] | None:
    """The data set's class names when they differ from the detector's, else ``None``."""
    names = yaml.safe_load(Path(data_yaml).read_text()).get("names", {})
    names = [names[k] for k in sorted(names)] if isinstance(names, dict) else list(names)
    return None if list(names) == list(detector.class_names) else names
