"""Seed 000's Algorithm B: segmentation and localization of an instrument tip in its ROI.

DESIGN.md §4. For each detected tip region ``(u_b, v_b, w_b, h_b)``:

1. crop the box out of the image, clipped to the image;
2. convert to gray (the luma, as the seed), or take the smallest of the three colour
   channels (``channel="min_rgb"``, an extension): metal is grey, tissue and fat are
   saturated, so the darkest channel keeps the instrument bright and turns yellow fat —
   as bright as metal in luma — dark; or ``channel="metal"`` (an extension), the darkest
   channel less half the chroma, ``min − (max − min)/2`` (rescaled to 0–255): grey in
   shadow stays above saturated tissue, so a jaw blade that faces away from the light is
   not lost to it;
3. median filter of size ``k_size`` (odd);
4. binary image by the inclusive range ``[tr_min, tr_max]`` (``cv2.inRange``), or by an
   automatic Otsu threshold (an extension: fixed thresholds break when the light
   changes);
5. outer contours;
6. keep each contour whose area ratio ``a / (w_b·h_b)`` lies in the open interval
   ``(ra_min, ra_max)`` (``a`` by ``cv2.contourArea``; ``w_b·h_b`` is the detector's box
   area, as printed in the seed, even where the crop is clipped);
7. barycenter (Eq. 12–13, a reconstruction **[R]**): centroid by image moments
   ``(m10/m00, m01/m00)`` of the union of the kept contours, filled, in full-image pixels.

When no contour passes, the tip falls back to the ROI centre and is flagged low quality.

Real frames (an extension, off by default: ``glint_reject``, ``min_share``). On wet tissue
the scope's light makes specular glints, white and nearly unsaturated, which a gray-level
threshold takes for metal; 91 % of the false tips of the detector trained on renders sat on
them (issue 16). With ``glint_reject`` the specular pixels (HSV ``V ≥ glint_v_min`` and
``S ≤ glint_s_max``, dilated by ``glint_dilate`` px to take their bright fringe) are left out
of the Otsu histogram and removed from the mask before step 5; a glint on a jaw leaves a
hole that the filled contour closes again, so the barycenter stays on the jaw. An ROI whose
segmented pixels are more than ``max_glint_share`` specular, or whose instrument pixels
(segmented, not specular, in the kept contours) cover less than ``min_share`` of the box,
is **rejected**: :attr:`TipEstimate.rejected` with a ``reason``, and
:class:`~scopepilot.vision.pipeline.TipPipeline` drops it instead of tracking the ROI
centre. ``channel="achroma"`` (``255 − S``, the HSV saturation inverted) marks grey, white
and black metal against red tissue; ``channel="achroma_frame"`` does so relative to the
frame's own tissue: metal reflects the red around it and is tinted, but stays less saturated
than the tissue under the same light; :meth:`AlgorithmBConfig.real` is the setting fitted on
real frames (``scopepilot fit-algorithm-b``, :mod:`scopepilot.vision.algorithm_b_fit`).

The tests judge the pixels alone, and close-up polished jaws are as white as a glint. A
detector trained on real frames is rarely confident on bare tissue, so ``keep_conf`` (off by
default) keeps the tip of every detection at or above that confidence whatever the tests
say: on the tuning video v07, 11 of the 12 instrument boxes whose only detection was
rejected had one at confidence ≥ 0.5 (10 of them Bipolar jaws), and none of the 4
rejections off the instruments did.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Literal

import cv2
import numpy as np
from pydantic import BaseModel, ConfigDict, Field, field_validator, model_validator

from scopepilot.vision.detection import Detection


class AlgorithmBConfig(BaseModel):
    """Parameters of Algorithm B (gray levels 0–255, pixels).

    Attributes
    ----------
    k_size : int
        Median filter aperture (odd, ≥ 1; 1 disables the filter).
    tr_min, tr_max : int
        Inclusive gray-level range of the instrument (``threshold="fixed"``).
    ra_min, ra_max : float
        Open interval of accepted contour area / box area.
    threshold : {"fixed", "otsu"}
        ``fixed`` uses ``[tr_min, tr_max]``; ``otsu`` picks the threshold ``t`` per ROI
        (Otsu's method) and keeps ``(t, 255]`` (``polarity="bright"``) or ``[0, t]``.
    polarity : {"bright", "dark"}
        Whether the instrument is brighter (metal on tissue) or darker than the
        background; used by ``otsu`` only.
    channel : {"luma", "min_rgb", "metal", "achroma", "achroma_frame"}
        The gray image: ``luma`` (``cv2.COLOR_BGR2GRAY``, the seed), the per-pixel
        minimum of B, G and R (achromatic brightness), that minimum less half the chroma
        ``max − min``, ``255 − S`` (HSV saturation, 0 where ``V < dark_v``), or
        ``255 − 128·S/S_frame`` with ``S_frame`` the frame's median saturation
        (:func:`frame_saturation`): the frame's typical tissue maps to 127, and
        ``tr_min = 255 − 128·β`` keeps the pixels less saturated than ``β·S_frame``
        (:func:`gray_image`; see the module docstring).
    dark_v : int
        Gray level (HSV V, 0–255) below which ``achroma`` and ``achroma_frame`` are 0: the
        hue and saturation of near-black pixels are JPEG noise (the scope's black vignette
        reads 0–12).
    glint_reject : bool
        Remove specular pixels from the mask and reject ROIs that are mostly specular
        (off by default; see the module docstring).
    glint_v_min, glint_s_max : int
        A pixel is specular when its HSV ``V ≥ glint_v_min`` and ``S ≤ glint_s_max`` (0–255).
    glint_dilate : int
        Radius (px) of the elliptic dilation of the specular pixels (0: none).
    max_glint_share : float
        Reject when more than this share of the segmented pixels is specular (1: never);
        ``glint_reject`` only.
    min_share : float
        Reject when the instrument pixels cover less than this share of the box area
        ``w_b·h_b`` (0: never, the seed's fallback to the ROI centre stays).
    keep_conf : float or None
        A detection of at least this confidence is never rejected (its barycenter, or the
        ROI centre flagged low quality, is kept); ``None`` (default): the tests decide alone.
        It needs the detector's confidence, so ``fit-algorithm-b`` (on label boxes) does not
        fit it; it is chosen with a detector on a tuning video.
    """

    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)  # NaN/inf refused, naming the field

    k_size: int = Field(3, ge=1, le=31)
    tr_min: int = Field(125, ge=0, le=255)
    tr_max: int = Field(255, ge=0, le=255)
    ra_min: float = Field(0.02, ge=0.0, le=1.0)
    ra_max: float = Field(0.95, gt=0.0, le=10.0)
    threshold: Literal["fixed", "otsu"] = "fixed"
    polarity: Literal["bright", "dark"] = "bright"
    channel: Literal["luma", "min_rgb", "metal", "achroma", "achroma_frame"] = "luma"
    dark_v: int = Field(24, ge=0, le=255)
    glint_reject: bool = False
    glint_v_min: int = Field(235, ge=0, le=255)
    glint_s_max: int = Field(50, ge=0, le=255)
    glint_dilate: int = Field(2, ge=0, le=15)
    max_glint_share: float = Field(1.0, ge=0.0, le=1.0)
    min_share: float = Field(0.0, ge=0.0, le=1.0)
    keep_conf: float | None = Field(None, ge=0.0, le=1.0)

    @classmethod
    def rendered(cls) -> "AlgorithmBConfig":
        """The setting for the rendered endoscope view: Otsu per ROI on the ``metal`` channel.

        On scenario IV-C's held-out renders with the true jaw boxes, Otsu on ``min_rgb``
        puts the barycenter 2.7 px (median) from the centroid of the rendered jaws, against
        4.0 px with the seed's setting. On a geometry-randomized tuning set of training
        scenes (docs/perception.md), with the shipped detector's boxes, ``metal`` brings it
        from 2.28 px to 2.00 px, and the 90th percentile from 7.2 px to 6.6 px.
        """
        return cls(threshold="otsu", channel="metal")

    @classmethod
    def real(cls) -> "AlgorithmBConfig":
        """The setting fitted on real frames (m2cai16 train videos v01–v06), for a real-trained detector.

        Produced by ``scopepilot fit-algorithm-b --data runs/m2cai/data.yaml --split train
        --check val --out perception.yaml`` (``runs/m2cai`` from ``scopepilot dataset import``,
        docs/perception.md): pixels less saturated than the frame's median (``achroma_frame``
        ≥ 128), specular pixels (V ≥ 220, S ≤ 70, dilated 4 px) removed; rejected when more
        than 60 % of the segmented pixels are specular or the instrument covers < 19.5 % of
        the box.

        On the label boxes of the training videos (2,242) 98.0 % yield a tip, and 34.8 % of
        2,012 boxes of the same sizes on tissue (95 % holding a glint) are rejected; the tips
        left on them sit on a glint 1.9 % of the time, against 8.3 % with the seed's setting
        and 11.2 % with :meth:`rendered`. The barycenter lies 11.0 px (median; p90 27.0 px)
        from the box centre, against 27.8 px with the seed's setting. On the tuning video v07
        (183 boxes, never used for a choice) 90.2 % yield a tip — Bipolar 26/42: close-up
        polished jaws are as white as a glint — and 30.1 % of 153 tissue boxes are rejected.
        """
        return cls(channel="achroma_frame", threshold="fixed", tr_min=128, tr_max=255, k_size=3, ra_min=0.02,
                   ra_max=1.0, glint_reject=True, glint_v_min=220, glint_s_max=70, glint_dilate=4,
                   max_glint_share=0.6, min_share=0.195)

    @field_validator("k_size")
    @classmethod
    def _odd(cls, k: int) -> int:
        if k % 2 != 1:
            raise ValueError(f"k_size must be odd (median filter aperture), got {k}")
        return k

    @model_validator(mode="after")
    def _ranges(self) -> "AlgorithmBConfig":
        if self.tr_min > self.tr_max:
            raise ValueError(f"tr_min ({self.tr_min}) must not exceed tr_max ({self.tr_max})")
        if self.ra_min >= self.ra_max:
            raise ValueError(f"ra_min ({self.ra_min}) must be below ra_max ({self.ra_max})")
        return self


@dataclass(frozen=True)
class TipEstimate:
    """A localized tip: the detection it came from and its barycenter.

    Attributes
    ----------
    detection : Detection
        The ROI.
    u, v : float
        Tip barycenter in full-image pixels.
    low_quality : bool
        True when no contour passed and ``(u, v)`` is the ROI centre (fallback).
    area_px : float
        Area of the kept region in pixels (0 for the fallback).
    share : float
        Instrument pixels (segmented, not specular, inside the kept contours) / box area.
    glint_share : float
        Share of the segmented pixels that the specular mask removed (0 without
        ``glint_reject``).
    rejected : bool
        True when the ROI yields no tip (``reason`` says why); the pipeline drops it.
    reason : str
        ``""``, ``"specular"`` (more than ``max_glint_share`` of the segmented pixels) or
        ``"no_instrument"`` (``share`` below ``min_share``).
    """

    detection: Detection
    u: float
    v: float
    low_quality: bool
    area_px: float
    share: float = 0.0
    glint_share: float = 0.0
    rejected: bool = False
    reason: str = ""


def _crop_bounds(det: Detection, width: int, height: int) -> tuple[int, int, int, int]:
    """Integer crop ``[x0, x1) × [y0, y1)`` of the box, clipped to the image."""
    x1, y1, x2, y2 = det.xyxy
    x0 = int(np.clip(np.floor(x1), 0, width))
    y0 = int(np.clip(np.floor(y1), 0, height))
    xe = int(np.clip(np.ceil(x2), 0, width))
    ye = int(np.clip(np.ceil(y2), 0, height))
    return x0, y0, xe, ye


def binarize(gray: np.ndarray, cfg: AlgorithmBConfig, exclude: np.ndarray | None = None) -> np.ndarray:
    """Steps 3–4: median filter then threshold; returns a 0/255 uint8 mask.

    ``exclude`` (0/255 uint8, the crop's size): pixels left out of Otsu's histogram (the
    specular ones, which would pull the threshold above the metal); ignored by ``fixed``.
    """
    filtered = cv2.medianBlur(gray, cfg.k_size) if cfg.k_size > 1 else gray
    if cfg.threshold == "fixed":
        return cv2.inRange(filtered, cfg.tr_min, cfg.tr_max)
    mode = cv2.THRESH_BINARY if cfg.polarity == "bright" else cv2.THRESH_BINARY_INV
    if exclude is None:
        _, mask = cv2.threshold(filtered, 0, 255, mode | cv2.THRESH_OTSU)
        return mask
    values = filtered[exclude == 0]
    if values.size == 0:  # the whole crop is specular: nothing to segment
        return np.zeros_like(filtered)
    t, _ = cv2.threshold(values.reshape(1, -1), 0, 255, cv2.THRESH_BINARY | cv2.THRESH_OTSU)
    _, mask = cv2.threshold(filtered, t, 255, mode)
    return mask


def specular_mask(bgr: np.ndarray, v_min: int, s_max: int, dilate_px: int) -> np.ndarray:
    """Specular highlights of a BGR image: HSV ``V ≥ v_min`` and ``S ≤ s_max``, dilated.

    Parameters
    ----------
    bgr : ndarray
        H×W×3 uint8 BGR (a crop or a whole frame).
    v_min, s_max : int
        Brightness floor and saturation ceiling (0–255).
    dilate_px : int
        Radius (px) of the elliptic dilation (0: none); it takes the bright, slightly
        coloured fringe around a glint, which a gray threshold would keep as metal.

    Returns
    -------
    ndarray
        H×W uint8 mask, 255 on specular pixels.
    """
    hsv = cv2.cvtColor(bgr, cv2.COLOR_BGR2HSV)
    mask = cv2.inRange(hsv, (0, 0, v_min), (180, s_max, 255))
    if dilate_px > 0:
        kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * dilate_px + 1, 2 * dilate_px + 1))
        mask = cv2.dilate(mask, kernel)
    return mask


#: ``achroma_frame`` maps the frame's median saturation to this level (then inverts it)
FRAME_S_LEVEL = 128.0
#: :func:`frame_saturation` reads every n-th pixel of every n-th row (a median needs no more)
FRAME_STRIDE = 4


def frame_saturation(image_bgr: np.ndarray, dark_v: int = 24) -> float:
    """The median HSV saturation (0–255) of a frame's pixels not darker than ``dark_v``, at least 1.

    Mostly tissue in a laparoscopic frame; the scale of ``channel="achroma_frame"``.
    """
    hsv = cv2.cvtColor(np.ascontiguousarray(image_bgr[::FRAME_STRIDE, ::FRAME_STRIDE]), cv2.COLOR_BGR2HSV)
    s = hsv[..., 1][hsv[..., 2] >= dark_v]
    return max(1.0, float(np.median(s))) if s.size else 1.0


def gray_image(crop_bgr: np.ndarray, channel: str, dark_v: int = 24, frame_s: float | None = None) -> np.ndarray:
    """Step 2: the uint8 gray image of a BGR crop for ``channel`` (see :class:`AlgorithmBConfig`).

    ``dark_v`` (gray level) is used by ``achroma`` and ``achroma_frame``; ``frame_s``, the
    frame's median saturation (:func:`frame_saturation`), by ``achroma_frame`` (required).
    """
    if channel == "luma":
        return cv2.cvtColor(crop_bgr, cv2.COLOR_BGR2GRAY)
    if channel in ("achroma", "achroma_frame"):
        hsv = cv2.cvtColor(crop_bgr, cv2.COLOR_BGR2HSV)
        if channel == "achroma":
            out = 255 - hsv[..., 1]
        else:
            if frame_s is None:
                raise ValueError("channel 'achroma_frame' needs the frame's saturation (frame_s)")
            scaled = np.minimum(hsv[..., 1].astype(np.float32) * (FRAME_S_LEVEL / frame_s), 255.0)
            out = (255.0 - scaled + 0.5).astype(np.uint8)  # rounded
        out[hsv[..., 2] < dark_v] = 0  # near-black: no colour to read, and the vignette is no metal
        return out
    lo = crop_bgr.min(axis=2)
    if channel == "min_rgb":
        return lo
    lo = lo.astype(np.int16)
    hi = crop_bgr.max(axis=2).astype(np.int16)
    # (3·min − max + 255) / 3 = (2/3)·(min − (max − min)/2) + 85: the whole range of
    # min − chroma/2, [−127.5, 255], maps exactly onto [0, 255]
    return ((3 * lo - hi + 255) // 3).astype(np.uint8)


def locate_tip(image_bgr: np.ndarray, det: Detection, cfg: AlgorithmBConfig | None = None,
               frame_s: float | None = None) -> TipEstimate:
    """Run Algorithm B on one ROI.

    Parameters
    ----------
    image_bgr : ndarray
        Full frame, H×W×3 uint8 BGR.
    det : Detection
        Tip region in full-image pixels.
    cfg : AlgorithmBConfig, optional
        Parameters; defaults when omitted.
    frame_s : float, optional
        The frame's median saturation for ``channel="achroma_frame"``; computed from
        ``image_bgr`` (:func:`frame_saturation`) when omitted. Give it when ``image_bgr`` is
        a cut-out of the frame (the fit does).

    Returns
    -------
    TipEstimate
        The barycenter in full-image pixels, or the ROI centre with ``low_quality=True``;
        ``rejected=True`` when the ROI yields no tip (``min_share``, ``glint_reject``).
    """
    cfg = cfg or AlgorithmBConfig()
    h, w = image_bgr.shape[:2]
    x0, y0, x1, y1 = _crop_bounds(det, w, h)
    fallback = TipEstimate(det, det.u, det.v, True, 0.0)
    if x1 - x0 < 1 or y1 - y0 < 1:  # box entirely outside the image
        return _judge(fallback, 0.0, 0.0, cfg)
    crop = image_bgr[y0:y1, x0:x1]
    if cfg.channel == "achroma_frame" and frame_s is None:
        frame_s = frame_saturation(image_bgr, cfg.dark_v)
    gray = gray_image(crop, cfg.channel, cfg.dark_v, frame_s)
    spec = specular_mask(crop, cfg.glint_v_min, cfg.glint_s_max, cfg.glint_dilate) if cfg.glint_reject else None
    mask = binarize(gray, cfg, exclude=spec)
    glint_share = 0.0
    if spec is not None:
        segmented = cv2.countNonZero(mask)
        glint_share = cv2.countNonZero(cv2.bitwise_and(mask, spec)) / segmented if segmented else 0.0
        mask = cv2.bitwise_and(mask, cv2.bitwise_not(spec))
    contours, _ = cv2.findContours(mask, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
    box_area = det.w * det.h
    kept = [c for c in contours if cfg.ra_min < cv2.contourArea(c) / box_area < cfg.ra_max]
    if not kept:
        return _judge(fallback, 0.0, glint_share, cfg)
    region = np.zeros_like(mask)
    cv2.drawContours(region, kept, -1, 255, thickness=cv2.FILLED)
    m = cv2.moments(region, binaryImage=True)
    if m["m00"] <= 0:
        return _judge(fallback, 0.0, glint_share, cfg)
    # the share counts the mask's own pixels, not the filled contours: a ring of glint fringe
    # around a removed glint fills to a disc, but holds few instrument pixels
    share = cv2.countNonZero(cv2.bitwise_and(region, mask)) / box_area
    # +x0/+y0: moments are in crop pixels; the barycenter is reported in full-image pixels
    tip = TipEstimate(det, x0 + m["m10"] / m["m00"], y0 + m["m01"] / m["m00"], False, float(m["m00"]))
    return _judge(tip, share, glint_share, cfg)


def _judge(tip: TipEstimate, share: float, glint_share: float, cfg: AlgorithmBConfig) -> TipEstimate:
    """``tip`` with its shares, rejected when it is mostly specular or holds too little instrument.

    A detection at or above ``keep_conf`` is kept whatever its pixels say.
    """
    tip = replace(tip, share=share, glint_share=glint_share)
    if cfg.keep_conf is not None and tip.detection.confidence >= cfg.keep_conf:
        return tip
    if cfg.glint_reject and glint_share > cfg.max_glint_share:
        return replace(tip, rejected=True, reason="specular")
    if share < cfg.min_share:  # min_share = 0 (the default) never rejects: the seed's fallback stays
        return replace(tip, rejected=True, reason="no_instrument")
    return tip
