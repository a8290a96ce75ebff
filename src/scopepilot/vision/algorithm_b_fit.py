"""Fit Algorithm B's thresholds on real frames that carry instrument boxes and no tip point.

``scopepilot fit-algorithm-b`` (issue 16). Real laparoscopic frames (m2cai16: a box around
each instrument's working end) say where an instrument is, not where its tip is, so the fit
asks two things of a setting of :class:`~scopepilot.vision.algorithm_b.AlgorithmBConfig`:

- **positives**, the ground-truth boxes, must yield a tip (not rejected): at least
  ``keep`` (98 %) of them;
- **negatives**, boxes of the same sizes placed on tissue away from every instrument box,
  glints preferred (:func:`place_negatives`), should be rejected: as many as possible.

The grid search (:func:`fit`) is two-staged, to stay within minutes on two cores:

1. *segmentation*: ``channel`` × threshold (Otsu, or a fixed ``[tr_min, 255]``) ×
   ``k_size`` (:data:`SEGMENTATION_GRID`; ``ra_max`` = :data:`RA_MAX`), with the glint
   rejection on at its nominal setting;
2. *glints*: the :data:`TOP_K` best segmentations × ``glint_v_min`` × ``glint_s_max`` ×
   ``glint_dilate`` (:data:`GLINT_GRID`), and each of them with the glint rejection off.

Every setting is run once per crop with nothing rejected; its rejection thresholds then
come from the measured shares (:func:`choose_thresholds`): for each ``max_glint_share`` of
:data:`GLINT_SHARES`, ``min_share`` is the largest value that still keeps ``keep`` of the
positives, and the pair rejecting most negatives wins. A setting is better when it rejects
more negatives; settings within :data:`TIE` of the best are ranked by the share of
positives whose barycenter lies on non-tissue pixels.

That share is a **proxy** of a barycenter on the instrument, not a measurement: a pixel is
"tissue" by colour alone (:func:`tissue_mask`: red to yellow hue, saturation ≥ 50, not
dark), so grey metal that reflects red tissue counts as tissue, pale tissue does not, and an
open grasper's barycenter between its jaws, on tissue, is right. The negatives are boxes on
mostly tissue-coloured pixels (or glints); an unlabelled instrument shaft of that colour
can still fall under one.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from itertools import product
from pathlib import Path
from typing import Callable, Iterable, Sequence

import cv2
import numpy as np

from scopepilot.vision.algorithm_b import AlgorithmBConfig, _crop_bounds, frame_saturation, locate_tip, specular_mask
from scopepilot.vision.detection import Detection

#: the share of positives that must yield a tip
KEEP = 0.98
#: the glint detector that places negatives and scores barycenters: HSV V ≥ 235, S ≤ 50, undilated
NEG_GLINT = (235, 50)
#: a negative keeps this far (px) from every instrument box
NEG_MARGIN_PX = 8
#: and at least this share of its pixels are tissue (:func:`tissue_mask`; glints do not count, or
#: a white shaft, a trocar's lettering or a specimen bag, all glint-coloured, would pass)
NEG_TISSUE_MIN = 0.5
#: tissue by colour (proxy): OpenCV hue (0–180) outside (35, 150) — red, orange, yellow —,
#: saturation ≥ 50 and V ≥ 24
TISSUE_HUES = (35, 150)
TISSUE_S_MIN = 50
TISSUE_V_MIN = 24
#: stage 1: segmentation settings (``None`` as threshold = Otsu)
SEGMENTATION_GRID = {
    "channel": ("luma", "min_rgb", "metal", "achroma", "achroma_frame"),
    "tr_min": (None, 64, 96, 128, 160, 176, 192, 208, 224),
    "k_size": (3, 5, 7),
}
#: not searched: a real box is drawn tight around the working end, which can fill it (an area
#: ratio ≥ 0.95 is an instrument, not noise); a first search over (0.95, 1.0) scored both alike
RA_MAX = 1.0
#: the glint setting of stage 1
NOMINAL_GLINT = {"glint_v_min": 235, "glint_s_max": 50, "glint_dilate": 2}
#: stage 2: glint settings tried on the best segmentations
GLINT_GRID = {"glint_v_min": (220, 235, 250), "glint_s_max": (30, 50, 70), "glint_dilate": (0, 2, 4)}
#: ``max_glint_share`` values tried by :func:`choose_thresholds`
GLINT_SHARES = tuple(round(0.3 + 0.05 * i, 2) for i in range(15))
TOP_K = 3
#: negative rejection within this of the best counts as a tie (ranked by the non-tissue proxy)
TIE = 0.005


@dataclass(frozen=True)
class Sample:
    """One box of a frame, cut out: what Algorithm B sees of it.

    Attributes
    ----------
    crop : ndarray
        The box clipped to its frame, H×W×3 uint8 BGR.
    det : Detection
        The box in crop pixels (its centre and size, px), so ``locate_tip(crop, det)`` is
        ``locate_tip(frame, box)`` shifted by the crop's corner.
    positive : bool
        A ground-truth instrument box (True) or a negative placed on tissue.
    frame : str
        The frame's file name.
    class_name : str
        The instrument class; ``""`` for a negative.
    glint_px : int
        Glint pixels in the box (:data:`NEG_GLINT`).
    frame_s : float
        The frame's median saturation (:func:`~scopepilot.vision.algorithm_b.frame_saturation`),
        which ``channel="achroma_frame"`` reads from the whole frame.
    """

    crop: np.ndarray
    det: Detection
    positive: bool
    frame: str
    class_name: str
    glint_px: int
    frame_s: float = 1.0


@dataclass
class SampleSet:
    """The samples of one split and how they were drawn (counts of frames and boxes)."""

    split: str
    samples: list[Sample] = field(default_factory=list)
    frames: int = 0
    boxes: int = 0
    negatives_placed: int = 0
    negatives_not_placed: int = 0

    @property
    def positives(self) -> list[Sample]:
        return [s for s in self.samples if s.positive]

    @property
    def negatives(self) -> list[Sample]:
        return [s for s in self.samples if not s.positive]


def tissue_mask(bgr: np.ndarray) -> np.ndarray:
    """Tissue by colour (a proxy; see the module docstring): H×W bool."""
    hsv = cv2.cvtColor(bgr, cv2.COLOR_BGR2HSV)
    h, s, v = hsv[..., 0], hsv[..., 1], hsv[..., 2]
    return ((h <= TISSUE_HUES[0]) | (h >= TISSUE_HUES[1])) & (s >= TISSUE_S_MIN) & (v >= TISSUE_V_MIN)


def glint_mask(bgr: np.ndarray) -> np.ndarray:
    """The glint detector of the fit (:data:`NEG_GLINT`, undilated): H×W bool."""
    return specular_mask(bgr, NEG_GLINT[0], NEG_GLINT[1], 0) > 0


def _box_sums(integral: np.ndarray, xs: np.ndarray, ys: np.ndarray, w: int, h: int) -> np.ndarray:
    """Sums of a mask over the boxes ``[x, x+w) × [y, y+h)`` (px) from its integral image."""
    return integral[ys + h, xs + w] - integral[ys, xs + w] - integral[ys + h, xs] + integral[ys, xs]


def place_negatives(image: np.ndarray, boxes: np.ndarray, rng: np.random.Generator) -> list[tuple[int, int, int, int]]:
    """One negative box per instrument box, of its size, on tissue away from every instrument box.

    Candidates lie on a grid of a quarter of the box size, inside the frame, at least
    :data:`NEG_MARGIN_PX` from every instrument box and every negative already placed, with
    at least :data:`NEG_TISSUE_MIN` of tissue pixels; the one with the most glint
    pixels is taken (ties at random), so that negatives hold glints where the frame has any.

    Parameters
    ----------
    image : ndarray
        The frame, H×W×3 uint8 BGR.
    boxes : ndarray
        Instrument boxes ``(M, 4)`` xyxy (px).
    rng : numpy.random.Generator

    Returns
    -------
    list of (x0, y0, x1, y1)
        Integer pixel edges; a box that fits nowhere has no negative.
    """
    H, W = image.shape[:2]
    occupied = np.zeros((H, W), np.uint8)
    for x0, y0, x1, y1 in boxes:
        occupied[_span(y0 - NEG_MARGIN_PX, y1 + NEG_MARGIN_PX, H), _span(x0 - NEG_MARGIN_PX, x1 + NEG_MARGIN_PX, W)] = 1
    glints = glint_mask(image)
    good = tissue_mask(image).astype(np.uint8)
    i_glint, i_good = cv2.integral(glints.astype(np.uint8)), cv2.integral(good)
    out = []
    for x0, y0, x1, y1 in boxes:
        w, h = max(1, int(round(x1 - x0))), max(1, int(round(y1 - y0)))
        if w >= W or h >= H:
            continue
        ys, xs = np.mgrid[0:H - h + 1:max(1, h // 4), 0:W - w + 1:max(1, w // 4)]
        xs, ys = xs.ravel(), ys.ravel()
        free = _box_sums(cv2.integral(occupied), xs, ys, w, h) == 0
        tissue = _box_sums(i_good, xs, ys, w, h) >= NEG_TISSUE_MIN * w * h
        ok = np.flatnonzero(free & tissue)
        if ok.size == 0:
            continue
        score = _box_sums(i_glint, xs[ok], ys[ok], w, h)
        best = ok[rng.choice(np.flatnonzero(score == score.max()))]
        bx, by = int(xs[best]), int(ys[best])
        out.append((bx, by, bx + w, by + h))
        occupied[_span(by - NEG_MARGIN_PX, by + h + NEG_MARGIN_PX, H), _span(bx - NEG_MARGIN_PX, bx + w + NEG_MARGIN_PX, W)] = 1
    return out


def _span(a: float, b: float, n: int) -> slice:
    """The pixel rows (or columns) ``[floor(a), ceil(b))`` clipped to ``[0, n)``."""
    return slice(int(np.clip(math.floor(a), 0, n)), int(np.clip(math.ceil(b), 0, n)))


def cut_sample(image: np.ndarray, xyxy: Sequence[float], positive: bool, frame: str, class_name: str,
               frame_s: float | None = None) -> Sample | None:
    """The :class:`Sample` of one box of ``image``; ``None`` when the box misses the frame."""
    x1, y1, x2, y2 = (float(c) for c in xyxy)
    if x2 <= x1 or y2 <= y1:
        return None
    det = Detection((x1 + x2) / 2, (y1 + y2) / 2, x2 - x1, y2 - y1, 1.0, 0, class_name or "tissue")
    cx0, cy0, cx1, cy1 = _crop_bounds(det, image.shape[1], image.shape[0])
    if cx1 - cx0 < 1 or cy1 - cy0 < 1:
        return None
    crop = np.ascontiguousarray(image[cy0:cy1, cx0:cx1])
    local = Detection(det.u - cx0, det.v - cy0, det.w, det.h, 1.0, 0, det.class_name)
    frame_s = frame_saturation(image) if frame_s is None else frame_s
    return Sample(crop, local, positive, frame, class_name, int(np.count_nonzero(glint_mask(crop))), frame_s)


def collect_samples(data_yaml: Path, split: str, seed: int = 0, max_frames: int | None = None,
                    on_frame: Callable[[int, int], None] | None = None) -> SampleSet:
    """Positives (the label boxes) and negatives (:func:`place_negatives`) of one split.

    Raises
    ------
    ValueError
        For a split the data file lacks, a split without images, an unreadable image or
        label file.
    """
    from scopepilot.vision.evaluation import data_class_names, read_image, read_yolo_labels, split_images

    names = data_class_names(data_yaml)
    files = split_images(data_yaml, split)[:max_frames]
    rng = np.random.default_rng(seed)
    out = SampleSet(split)
    for n, f in enumerate(files):
        image = read_image(f)
        try:
            cls, boxes = read_yolo_labels(f, image.shape[1], image.shape[0])
        except (IndexError, ValueError) as exc:  # rows of other than 5 numbers, text, a blank-only file
            raise ValueError(f"the label file of '{f}' is no YOLO box list (rows 'cls cx cy w h'): {exc}") from None
        frame_s = frame_saturation(image)  # the default dark_v: the grid does not vary it
        for c, box in zip(cls, boxes):
            s = cut_sample(image, box, True, f.name, names[c] if 0 <= c < len(names) else str(c), frame_s)
            if s is not None:
                out.samples.append(s)
                out.boxes += 1
        negatives = place_negatives(image, boxes, rng)
        out.negatives_placed += len(negatives)
        out.negatives_not_placed += len(boxes) - len(negatives)
        out.samples += [s for box in negatives if (s := cut_sample(image, box, False, f.name, "", frame_s)) is not None]
        out.frames += 1
        if on_frame is not None:
            on_frame(n + 1, len(files))
    return out


@dataclass(frozen=True)
class Measured:
    """Algorithm B's output on every sample, for one setting, before any rejection.

    ``share``, ``glint_share``: as :class:`~scopepilot.vision.algorithm_b.TipEstimate`'s;
    ``du``, ``dv``: barycenter less box centre (px); ``on_tissue``, ``on_glint``: whether the
    barycenter pixel is tissue (:func:`tissue_mask`) or a glint (:func:`glint_mask`);
    ``low_quality``: no contour passed (the ROI centre).
    """

    share: np.ndarray
    glint_share: np.ndarray
    du: np.ndarray
    dv: np.ndarray
    on_tissue: np.ndarray
    on_glint: np.ndarray
    low_quality: np.ndarray
    rejected: np.ndarray


def measure(samples: Sequence[Sample], cfg: AlgorithmBConfig, probe_pixels: bool = True) -> Measured:
    """Run :func:`~scopepilot.vision.algorithm_b.locate_tip` on every sample with ``cfg``.

    ``rejected`` is ``cfg``'s own verdict; the shares let :func:`choose_thresholds` try
    others. ``probe_pixels=False`` skips the tissue and glint look-ups (the grid's speed).
    """
    rows = []
    for s in samples:
        t = locate_tip(s.crop, s.det, cfg, frame_s=s.frame_s)
        iu = int(np.clip(round(t.u), 0, s.crop.shape[1] - 1))
        iv = int(np.clip(round(t.v), 0, s.crop.shape[0] - 1))
        px = s.crop[iv:iv + 1, iu:iu + 1]
        tissue = bool(tissue_mask(px)[0, 0]) if probe_pixels else False
        glint = bool(glint_mask(px)[0, 0]) if probe_pixels else False
        rows.append((t.share, t.glint_share, t.u - s.det.u, t.v - s.det.v, tissue, glint, t.low_quality, t.rejected))
    cols = list(zip(*rows)) if rows else [()] * 8
    return Measured(*(np.asarray(c, dtype=float if i < 4 else bool) for i, c in enumerate(cols)))


def rejected_by(m: Measured, glint_reject: bool, min_share: float, max_glint_share: float) -> np.ndarray:
    """Which samples :func:`locate_tip`'s rule rejects with these thresholds (bool per sample)."""
    out = m.share < min_share
    if glint_reject:
        out |= m.glint_share > max_glint_share
    return out


def choose_thresholds(pos: Measured, neg: Measured, glint_reject: bool, keep: float = KEEP) -> tuple[float, float]:
    """``(min_share, max_glint_share)`` that keep ``keep`` of the positives and reject most negatives.

    For each ``max_glint_share`` of :data:`GLINT_SHARES` (1 alone without ``glint_reject``),
    ``min_share`` is the largest value, floored to 0.001, that keeps at least ``keep`` of the
    positives; the pair that rejects the most negatives is returned (the larger
    ``max_glint_share`` on a tie: it rejects fewer positives).
    """
    n_pos = len(pos.share)
    need = math.ceil(keep * n_pos - 1e-9)
    best: tuple[float, float, float] | None = None
    for g in (GLINT_SHARES if glint_reject else (1.0,)):
        passing = np.sort(pos.share[pos.glint_share <= g] if glint_reject else pos.share)[::-1]
        if need > len(passing):
            continue
        t = math.floor(passing[need - 1] * 1000) / 1000 if need > 0 else 1.0
        rej = float(np.mean(rejected_by(neg, glint_reject, t, g))) if len(neg.share) else 0.0
        if best is None or rej >= best[0]:
            best = (rej, t, g)
    if best is None:  # even with no glint rule the positives are not kept: reject nothing
        return 0.0, 1.0
    return best[1], best[2]


def summarize(samples: Sequence[Sample], m: Measured) -> dict:
    """The figures of one setting: positives with a tip, negatives rejected, where the barycenters sit.

    Offsets are the barycenter's distance from the box centre (px, and over the box
    diagonal); ``on_non_tissue`` is the proxy of the module docstring.
    """
    pos = np.array([s.positive for s in samples], bool)
    diag = np.array([math.hypot(s.det.w, s.det.h) for s in samples])
    glinty = np.array([s.glint_px > 0 for s in samples], bool)
    kept_pos = pos & ~m.rejected
    dist = np.hypot(m.du, m.dv)
    out = {
        "positives": int(pos.sum()), "positives_with_tip": int(kept_pos.sum()),
        "positive_keep": _rate(kept_pos.sum(), pos.sum()),
        "negatives": int((~pos).sum()), "negatives_rejected": int((~pos & m.rejected).sum()),
        "negative_reject": _rate((~pos & m.rejected).sum(), (~pos).sum()),
        "negatives_with_glint": int((~pos & glinty).sum()),
        "negative_with_glint_reject": _rate((~pos & glinty & m.rejected).sum(), (~pos & glinty).sum()),
        "negative_tips_on_glint": _rate((~pos & ~m.rejected & m.on_glint).sum(), (~pos & ~m.rejected).sum()),
        "positive_low_quality": int((kept_pos & m.low_quality).sum()),
        "barycenter_offset_px": _quantiles(dist[kept_pos]),
        "barycenter_offset_over_diagonal": _quantiles(dist[kept_pos] / diag[kept_pos]),
        "barycenter_on_non_tissue": _rate((kept_pos & ~m.on_tissue).sum(), kept_pos.sum()),
        "barycenter_on_glint": _rate((kept_pos & m.on_glint).sum(), kept_pos.sum()),
        "positive_keep_by_class": {},
    }
    for name in sorted({s.class_name for s in samples if s.positive}):
        sel = pos & np.array([s.class_name == name for s in samples])
        out["positive_keep_by_class"][name] = {"boxes": int(sel.sum()), "keep": _rate((sel & ~m.rejected).sum(), sel.sum())}
    return out


def _rate(num, den) -> float | None:
    return float(num) / float(den) if den else None


def _quantiles(x: np.ndarray) -> dict:
    if x.size == 0:
        return {"median": None, "p90": None}
    return {"median": float(np.median(x)), "p90": float(np.percentile(x, 90))}


@dataclass(frozen=True)
class Trial:
    """One setting of the grid, its thresholds and its score on the fitting samples."""

    cfg: AlgorithmBConfig
    positive_keep: float
    negative_reject: float
    on_non_tissue: float

    def row(self) -> dict:
        c = self.cfg
        return {"channel": c.channel, "threshold": c.threshold, "tr_min": c.tr_min if c.threshold == "fixed" else None,
                "k_size": c.k_size, "ra_max": c.ra_max, "glint_reject": c.glint_reject,
                "glint_v_min": c.glint_v_min, "glint_s_max": c.glint_s_max, "glint_dilate": c.glint_dilate,
                "max_glint_share": c.max_glint_share, "min_share": c.min_share,
                "positive_keep": self.positive_keep, "negative_reject": self.negative_reject,
                "barycenter_on_non_tissue": self.on_non_tissue}


def trial(pos: Sequence[Sample], neg: Sequence[Sample], cfg: AlgorithmBConfig, keep: float = KEEP) -> Trial:
    """Measure ``cfg`` on the samples, choose its rejection thresholds, score it."""
    mp, mn = measure(pos, cfg, probe_pixels=True), measure(neg, cfg, probe_pixels=False)
    min_share, max_glint = choose_thresholds(mp, mn, cfg.glint_reject, keep)
    cfg = cfg.model_copy(update={"min_share": min_share, "max_glint_share": max_glint})
    rp, rn = rejected_by(mp, cfg.glint_reject, min_share, max_glint), rejected_by(mn, cfg.glint_reject, min_share, max_glint)
    kept = ~rp
    on_non_tissue = float(np.mean(~mp.on_tissue[kept])) if kept.any() else 0.0
    return Trial(cfg, float(kept.mean()) if len(kept) else 0.0, float(rn.mean()) if len(rn) else 0.0, on_non_tissue)


def rank(trials: Iterable[Trial]) -> list[Trial]:
    """Best first: most negatives rejected; within :data:`TIE` of the best, most barycenters off tissue."""
    trials = sorted(trials, key=lambda t: -t.negative_reject)
    if not trials:
        return []
    top = trials[0].negative_reject
    near = sorted((t for t in trials if t.negative_reject >= top - TIE), key=lambda t: (-t.on_non_tissue, -t.negative_reject))
    return near + [t for t in trials if t.negative_reject < top - TIE]


def segmentation_settings() -> list[AlgorithmBConfig]:
    """Stage 1 (:data:`SEGMENTATION_GRID`), glint rejection at :data:`NOMINAL_GLINT`."""
    g = SEGMENTATION_GRID
    out = []
    for channel, tr, k in product(g["channel"], g["tr_min"], g["k_size"]):
        threshold = {"threshold": "otsu"} if tr is None else {"threshold": "fixed", "tr_min": tr, "tr_max": 255}
        out.append(AlgorithmBConfig(channel=channel, k_size=k, ra_max=RA_MAX, glint_reject=True, **threshold, **NOMINAL_GLINT))
    return out


def glint_settings(base: AlgorithmBConfig) -> list[AlgorithmBConfig]:
    """Stage 2 (:data:`GLINT_GRID`) on one segmentation, and that segmentation without glint rejection."""
    g = GLINT_GRID
    out = [base.model_copy(update={"glint_reject": False})]
    for v, s, d in product(g["glint_v_min"], g["glint_s_max"], g["glint_dilate"]):
        out.append(base.model_copy(update={"glint_reject": True, "glint_v_min": v, "glint_s_max": s, "glint_dilate": d}))
    return out


@dataclass
class FitResult:
    """The fitted setting, the grid's trials (best first) and the figures on the fitting samples."""

    cfg: AlgorithmBConfig
    stage1: list[Trial]
    stage2: list[Trial]
    figures: dict


def fit(samples: SampleSet, keep: float = KEEP, segmentations: Sequence[AlgorithmBConfig] | None = None,
        glints: Callable[[AlgorithmBConfig], list[AlgorithmBConfig]] = glint_settings, top_k: int = TOP_K,
        on_trial: Callable[[int, int], None] | None = None) -> FitResult:
    """The two-stage grid search of the module docstring on one split's samples.

    Parameters
    ----------
    samples : SampleSet
        From :func:`collect_samples` (the training split).
    keep : float
        Share of positives that must yield a tip.
    segmentations, glints, top_k
        The grid (tests give smaller ones); defaults :func:`segmentation_settings`,
        :func:`glint_settings`, :data:`TOP_K`.
    on_trial : callable, optional
        Called with ``(done, total)`` after each setting of a stage.

    Raises
    ------
    ValueError
        When the split has no positive box.
    """
    pos, neg = samples.positives, samples.negatives
    if not pos:
        raise ValueError(f"split '{samples.split}' has no instrument box to fit on")
    stage1 = rank(_run(pos, neg, list(segmentations or segmentation_settings()), keep, on_trial))
    second = [c for t in _distinct(stage1, top_k) for c in glints(t.cfg)]
    stage2 = rank(_run(pos, neg, second, keep, on_trial))
    best = stage2[0].cfg
    return FitResult(best, stage1, stage2, summarize(samples.samples, measure(samples.samples, best)))


def _run(pos, neg, cfgs: list[AlgorithmBConfig], keep: float, on_trial) -> list[Trial]:
    out = []
    for i, c in enumerate(cfgs):
        out.append(trial(pos, neg, c, keep))
        if on_trial is not None:
            on_trial(i + 1, len(cfgs))
    return out


def _distinct(trials: list[Trial], k: int) -> list[Trial]:
    """The first ``k`` trials of different segmentations."""
    seen, out = set(), []
    for t in trials:
        key = (t.cfg.channel, t.cfg.threshold, t.cfg.tr_min, t.cfg.k_size, t.cfg.ra_max)
        if key not in seen:
            seen.add(key)
            out.append(t)
        if len(out) == k:
            break
    return out


def evaluate(samples: SampleSet, cfg: AlgorithmBConfig) -> dict:
    """The figures of ``cfg`` (its own thresholds) on a split's samples, with how they were drawn."""
    return {"split": samples.split, "frames": samples.frames, "negatives_not_placed": samples.negatives_not_placed,
            **summarize(samples.samples, measure(samples.samples, cfg))}


def config_dict(cfg: AlgorithmBConfig) -> dict:
    """``cfg`` as the ``perception.algorithm_b`` mapping ``track --config`` reads."""
    return cfg.model_dump(mode="json")


__all__ = [
    "KEEP", "Sample", "SampleSet", "Measured", "Trial", "FitResult", "tissue_mask", "glint_mask", "place_negatives",
    "cut_sample", "collect_samples", "measure", "rejected_by", "choose_thresholds", "summarize", "trial", "rank",
    "segmentation_settings", "glint_settings", "fit", "evaluate", "config_dict",
]
