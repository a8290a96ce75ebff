"""Tip-region detections and the detector interface (DESIGN.md §4, seed 000 Appendix B).

A detection is seed 000's ROI tuple ``(u_b, v_b, w_b, h_b, c_b, p_b)``: box centre and
size in pixels of the full (not letterboxed) image, the detector's confidence and the
class. Every backend (ONNX Runtime, Ultralytics) returns this one type.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Protocol, Sequence, runtime_checkable

import numpy as np


@dataclass(frozen=True)
class Detection:
    """One detected instrument-tip region.

    Parameters
    ----------
    u, v : float
        Box centre in pixels of the full image (u to the right, v down).
    w, h : float
        Box width and height in pixels (> 0).
    confidence : float
        Detector confidence in [0, 1].
    class_id : int
        Index into the detector's ``class_names``.
    class_name : str
        Human-readable class (e.g. ``"grasper"``).
    """

    u: float
    v: float
    w: float
    h: float
    confidence: float
    class_id: int
    class_name: str

    def __post_init__(self) -> None:
        values = (self.u, self.v, self.w, self.h, self.confidence)
        if not all(math.isfinite(float(x)) for x in values):
            raise ValueError(
                f"detection: non-finite value in box/confidence {values}; "
                "the detector produced NaN/inf, check the model file and the input frame"
            )
        if self.w <= 0 or self.h <= 0:
            raise ValueError(f"detection: box size must be positive, got w={self.w}, h={self.h}")
        if not 0.0 <= self.confidence <= 1.0:
            raise ValueError(f"detection: confidence must be in [0, 1], got {self.confidence}")
        if self.class_id < 0:
            raise ValueError(f"detection: class_id must be >= 0, got {self.class_id}")

    @property
    def xyxy(self) -> tuple[float, float, float, float]:
        """Corners ``(x1, y1, x2, y2)`` in pixels."""
        return (self.u - self.w / 2, self.v - self.h / 2, self.u + self.w / 2, self.v + self.h / 2)

    @classmethod
    def from_xyxy(
        cls, x1: float, y1: float, x2: float, y2: float, confidence: float, class_id: int, class_name: str
    ) -> "Detection":
        """Build from corner coordinates in pixels."""
        return cls(
            u=(x1 + x2) / 2, v=(y1 + y2) / 2, w=x2 - x1, h=y2 - y1,
            confidence=confidence, class_id=class_id, class_name=class_name,
        )


@runtime_checkable
class Detector(Protocol):
    """Anything that finds tip regions in a BGR frame."""

    @property
    def class_names(self) -> Sequence[str]:
        """Class names, indexed by ``class_id``."""
        ...

    def detect(self, image_bgr: np.ndarray) -> list[Detection]:
        """Tip regions in ``image_bgr`` (H×W×3 uint8, OpenCV BGR order)."""
        ...


class FrameError(ValueError):
    """A frame that cannot be processed (empty, wrong shape or dtype)."""


def validate_frame(image: object) -> np.ndarray:
    """Check that ``image`` is a usable BGR frame and return it as an array.

    Raises
    ------
    FrameError
        With a message naming what is wrong, for ``None``, empty, non-uint8 or
        non-3-channel input.
    """
    if image is None:
        raise FrameError("frame: got None (the video/camera returned no image; corrupt or ended stream)")
    if not isinstance(image, np.ndarray):
        raise FrameError(f"frame: expected a numpy array, got {type(image).__name__}")
    if image.size == 0:
        raise FrameError(f"frame: empty image of shape {image.shape}")
    if image.dtype != np.uint8:
        raise FrameError(f"frame: expected dtype uint8 (8-bit BGR), got {image.dtype}")
    if image.ndim != 3 or image.shape[2] != 3:
        raise FrameError(f"frame: expected an H×W×3 BGR image, got shape {image.shape}")
    return image
