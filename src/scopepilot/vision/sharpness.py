"""Image sharpness and a defocus model, for the image-based definition (focus) control.

:func:`laplacian_variance` is the classic focus measure (variance of the Laplacian,
Pech-Pacheco et al. 2000) over a region of interest. :func:`defocus_blur` is the thin-lens
picture of a fixed-focus scope: the blur circle grows with ``|1/d − 1/d_foc|``.
"""

from __future__ import annotations

import math

import cv2
import numpy as np


def laplacian_variance(image: np.ndarray, roi: tuple[int, int, int, int] | None = None) -> float:
    """Variance of the Laplacian of ``image`` (gray or BGR) inside ``roi = (x, y, w, h)`` (px).

    Larger is sharper. The ROI is clipped to the image; an empty ROI is an error.
    """
    if image is None or image.size == 0:
        raise ValueError("sharpness: empty image")
    gray = cv2.cvtColor(image, cv2.COLOR_BGR2GRAY) if image.ndim == 3 else image
    if roi is not None:
        x, y, w, h = (int(round(v)) for v in roi)
        x0, y0 = max(0, x), max(0, y)
        x1, y1 = min(gray.shape[1], x + w), min(gray.shape[0], y + h)
        if x1 <= x0 or y1 <= y0:
            raise ValueError(f"sharpness: region {roi} lies outside the {gray.shape[1]}x{gray.shape[0]} image")
        gray = gray[y0:y1, x0:x1]
    return float(cv2.Laplacian(gray.astype(np.float64), cv2.CV_64F).var())


def blur_sigma(d: float, d_foc: float, strength: float) -> float:
    """Gaussian blur σ (px) of a scene at distance ``d`` (m) for a scope focused at ``d_foc`` (m).

    ``σ = strength · |1/d − 1/d_foc|`` with ``strength`` in px·m (the thin-lens blur circle
    is proportional to the aperture times ``|1/d − 1/d_foc|``).
    """
    if d <= 0 or d_foc <= 0:
        raise ValueError("defocus: distances must be positive")
    return strength * abs(1.0 / d - 1.0 / d_foc)


def defocus_blur(image: np.ndarray, d: float, d_foc: float, strength: float = 1.0) -> np.ndarray:
    """``image`` as seen at distance ``d`` by a scope focused at ``d_foc`` (Gaussian defocus)."""
    sigma = blur_sigma(d, d_foc, strength)
    if sigma < 1e-3:
        return image.copy()
    k = 2 * int(math.ceil(3 * sigma)) + 1
    return cv2.GaussianBlur(image, (k, k), sigmaX=sigma, sigmaY=sigma)
