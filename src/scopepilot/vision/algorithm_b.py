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
"""

from __future__ import annotations

from dataclasses import dataclass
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
    channel : {"luma", "min_rgb", "metal"}
        The gray image: ``luma`` (``cv2.COLOR_BGR2GRAY``, the seed), the per-pixel
        minimum of B, G and R (achromatic brightness), or that minimum less half the chroma
        ``max − min`` (:func:`gray_image`; see the module docstring).
    """

    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)  # NaN/inf refused, naming the field

    k_size: int = Field(3, ge=1, le=31)
    tr_min: int = Field(125, ge=0, le=255)
    tr_max: int = Field(255, ge=0, le=255)
    ra_min: float = Field(0.02, ge=0.0, le=1.0)
    ra_max: float = Field(0.95, gt=0.0, le=10.0)
    threshold: Literal["fixed", "otsu"] = "fixed"
    polarity: Literal["bright", "dark"] = "bright"
    channel: Literal["luma", "min_rgb", "metal"] = "luma"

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
    """

    detection: Detection
    u: float
    v: float
    low_quality: bool
    area_px: float


def _crop_bounds(det: Detection, width: int, height: int) -> tuple[int, int, int, int]:
    """Integer crop ``[x0, x1) × [y0, y1)`` of the box, clipped to the image."""
    x1, y1, x2, y2 = det.xyxy
    x0 = int(np.clip(np.floor(x1), 0, width))
    y0 = int(np.clip(np.floor(y1), 0, height))
    xe = int(np.clip(np.ceil(x2), 0, width))
    ye = int(np.clip(np.ceil(y2), 0, height))
    return x0, y0, xe, ye


def binarize(gray: np.ndarray, cfg: AlgorithmBConfig) -> np.ndarray:
    """Steps 3–4: median filter then threshold; returns a 0/255 uint8 mask."""
    filtered = cv2.medianBlur(gray, cfg.k_size) if cfg.k_size > 1 else gray
    if cfg.threshold == "fixed":
        return cv2.inRange(filtered, cfg.tr_min, cfg.tr_max)
    mode = cv2.THRESH_BINARY if cfg.polarity == "bright" else cv2.THRESH_BINARY_INV
    _, mask = cv2.threshold(filtered, 0, 255, mode | cv2.THRESH_OTSU)
    return mask


def gray_image(crop_bgr: np.ndarray, channel: str) -> np.ndarray:
    """Step 2: the uint8 gray image of a BGR crop for ``channel`` (see :class:`AlgorithmBConfig`)."""
    if channel == "luma":
        return cv2.cvtColor(crop_bgr, cv2.COLOR_BGR2GRAY)
    lo = crop_bgr.min(axis=2)
    if channel == "min_rgb":
        return lo
    lo = lo.astype(np.int16)
    hi = crop_bgr.max(axis=2).astype(np.int16)
    # (3·min − max + 255) / 3 = (2/3)·(min − (max − min)/2) + 85: the whole range of
    # min − chroma/2, [−127.5, 255], maps exactly onto [0, 255]
    return ((3 * lo - hi + 255) // 3).astype(np.uint8)


def locate_tip(image_bgr: np.ndarray, det: Detection, cfg: AlgorithmBConfig | None = None) -> TipEstimate:
    """Run Algorithm B on one ROI.

    Parameters
    ----------
    image_bgr : ndarray
        Full frame, H×W×3 uint8 BGR.
    det : Detection
        Tip region in full-image pixels.
    cfg : AlgorithmBConfig, optional
        Parameters; defaults when omitted.

    Returns
    -------
    TipEstimate
        The barycenter in full-image pixels, or the ROI centre with ``low_quality=True``.
    """
    cfg = cfg or AlgorithmBConfig()
    h, w = image_bgr.shape[:2]
    x0, y0, x1, y1 = _crop_bounds(det, w, h)
    fallback = TipEstimate(det, det.u, det.v, True, 0.0)
    if x1 - x0 < 1 or y1 - y0 < 1:  # box entirely outside the image
        return fallback
    crop = image_bgr[y0:y1, x0:x1]
    gray = gray_image(crop, cfg.channel)
    mask = binarize(gray, cfg)
    contours, _ = cv2.findContours(mask, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
    box_area = det.w * det.h
    kept = [c for c in contours if cfg.ra_min < cv2.contourArea(c) / box_area < cfg.ra_max]
    if not kept:
        return fallback
    region = np.zeros_like(mask)
    cv2.drawContours(region, kept, -1, 255, thickness=cv2.FILLED)
    m = cv2.moments(region, binaryImage=True)
    if m["m00"] <= 0:
        return fallback
    # +x0/+y0: moments are in crop pixels; the barycenter is reported in full-image pixels
    return TipEstimate(det, x0 + m["m10"] / m["m00"], y0 + m["m01"] / m["m00"], False, float(m["m00"]))
