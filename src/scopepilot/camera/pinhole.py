"""Pinhole camera model of the laparoscope (DESIGN.md §1, seed 000 Eq. C.1).

Frames follow OpenCV: z along the optical axis (forward), x to the image right,
y to the image bottom. Pixel coordinates ``(u, v)`` are measured from the top-left
corner; the principal point ``(u0, v0)`` defaults to the image centre, so an
image of ``2·u0 × 2·v0`` pixels has half diagonal ``D = √(u0² + v0²)`` (Appendix G).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class PinholeCamera:
    """Intrinsics of an ideal (undistorted) pinhole camera.

    Parameters
    ----------
    width, height : int
        Image size in pixels.
    fu, fv : float
        Focal lengths in pixels.
    u0, v0 : float
        Principal point in pixels.

    Examples
    --------
    >>> cam = PinholeCamera.from_hfov(640, 480, math.radians(70))
    >>> round(cam.fu, 1)
    457.0
    >>> cam.project(np.array([0.0, 0.0, 0.1])).tolist()
    [320.0, 240.0]
    """

    width: int
    height: int
    fu: float
    fv: float
    u0: float
    v0: float

    def __post_init__(self) -> None:
        if self.width <= 0 or self.height <= 0:
            raise ValueError(f"camera: image size must be positive, got {self.width}x{self.height}")
        if not (self.fu > 0 and self.fv > 0):
            raise ValueError(f"camera: focal lengths must be positive, got fu={self.fu}, fv={self.fv}")

    @classmethod
    def from_hfov(
        cls, width: int, height: int, hfov: float, u0: float | None = None, v0: float | None = None
    ) -> "PinholeCamera":
        """Square-pixel camera from its horizontal field of view ``hfov`` (rad)."""
        if not 0.0 < hfov < math.pi:
            raise ValueError(f"camera: horizontal field of view must be in (0, π) rad, got {hfov}")
        f = 0.5 * width / math.tan(0.5 * hfov)
        return cls(
            width=width,
            height=height,
            fu=f,
            fv=f,
            u0=0.5 * width if u0 is None else u0,
            v0=0.5 * height if v0 is None else v0,
        )

    @property
    def K(self) -> np.ndarray:
        """3×3 intrinsic matrix."""
        return np.array([[self.fu, 0.0, self.u0], [0.0, self.fv, self.v0], [0.0, 0.0, 1.0]])

    @property
    def half_diagonal(self) -> float:
        """``D = √(u0² + v0²)`` in pixels: the largest distance a tip can have from the centre."""
        return math.hypot(self.u0, self.v0)

    def project(self, cam_p: np.ndarray) -> np.ndarray:
        """Pixel coordinates ``(u, v)`` of camera-frame points ``(..., 3)`` (m).

        Points at or behind the lens plane (``z ≤ 0``) have no image; they map to NaN.
        """
        p = np.asarray(cam_p, dtype=float)
        z = p[..., 2]
        front = z > 0
        uv = np.full(p.shape[:-1] + (2,), np.nan)
        # Index only the points in front: no division by zero, and no errstate context (slow at 500 Hz).
        uv[front, 0] = self.fu * p[front, 0] / z[front] + self.u0
        uv[front, 1] = self.fv * p[front, 1] / z[front] + self.v0
        return uv

    def backproject(self, uv: np.ndarray, depth: np.ndarray | float) -> np.ndarray:
        """Camera-frame point (m) seen at pixel ``uv`` at optical-axis depth ``depth`` (m)."""
        uv = np.asarray(uv, dtype=float)
        z = np.asarray(depth, dtype=float)
        x = (uv[..., 0] - self.u0) / self.fu * z
        y = (uv[..., 1] - self.v0) / self.fv * z
        return np.stack([x, y, np.broadcast_to(z, x.shape)], axis=-1)

    def bearing(self, uv: np.ndarray) -> np.ndarray:
        """Unit viewing ray ``K⁻¹[u, v, 1] / ‖·‖`` in the camera frame."""
        ray = self.backproject(uv, 1.0)
        return ray / np.linalg.norm(ray, axis=-1, keepdims=True)

    def distance_from_centre(self, uv: np.ndarray) -> np.ndarray:
        """Pixel distance ``d = ‖(u − u0, v − v0)‖``."""
        uv = np.asarray(uv, dtype=float)
        return np.hypot(uv[..., 0] - self.u0, uv[..., 1] - self.v0)

    def in_image(self, uv: np.ndarray, margin: float = 0.0) -> np.ndarray:
        """True where ``uv`` lies inside the image, at least ``margin`` px from its border."""
        uv = np.asarray(uv, dtype=float)
        u, v = uv[..., 0], uv[..., 1]
        with np.errstate(invalid="ignore"):
            return (u >= margin) & (u <= self.width - margin) & (v >= margin) & (v <= self.height - margin)
