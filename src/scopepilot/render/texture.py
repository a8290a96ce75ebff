"""Procedural organ-like textures: reds and pinks, yellow fat, dark vessels (numpy + OpenCV).

Deterministic by seed: the same seed gives the same image byte for byte. The pattern is
smooth multi-scale noise for the parenchyma, thresholded blobs for fat and branching
random walks for vessels, so that a detector trained on it sees texture at every scale.
"""

from __future__ import annotations

import cv2
import numpy as np


def _smooth_noise(rng: np.random.Generator, size: int, cells: int) -> np.ndarray:
    """Noise in [0, 1] varying on a scale of ``size / cells`` pixels."""
    coarse = rng.random((cells, cells)).astype(np.float32)
    return cv2.resize(coarse, (size, size), interpolation=cv2.INTER_CUBIC).clip(0.0, 1.0)


def organ_texture(seed: int, size: int = 1024, hue_shift: float = 0.0, fat: float = 0.2,
                  vessels: int = 24) -> np.ndarray:
    """An RGB (``size × size × 3``, uint8) organ-surface texture.

    Parameters
    ----------
    seed : int
        Random seed; the same seed gives the same texture.
    size : int
        Side length (px), at least 32.
    hue_shift : float
        Shift of the base colour from deep red (−1) to pink (+1); domain randomization.
    fat : float
        Fraction of the surface covered by yellow fat (0 … 0.8).
    vessels : int
        Number of vessel trees.
    """
    if size < 32:
        raise ValueError(f"texture: size must be at least 32 px, got {size}")
    if not 0.0 <= fat <= 0.8:
        raise ValueError(f"texture: fat must be in [0, 0.8], got {fat}")
    rng = np.random.default_rng(seed)
    n = (0.45 * _smooth_noise(rng, size, 6) + 0.25 * _smooth_noise(rng, size, 20) + 0.18 * _smooth_noise(rng, size, 64)
         + 0.12 * rng.random((size, size)).astype(np.float32))  # the last: per-texel grain, detail a focus measure sees
    h = float(np.clip(hue_shift, -1.0, 1.0))
    deep = np.array([120.0, 20.0, 25.0]) + h * np.array([20.0, 15.0, 15.0])
    pink = np.array([215.0, 105.0, 110.0]) + h * np.array([20.0, 40.0, 40.0])
    img = deep + (pink - deep) * n[..., None]
    if fat > 0:
        blob = _smooth_noise(rng, size, 10)
        level = np.quantile(blob, 1.0 - fat)
        mask = np.clip((blob - level) / 0.05, 0.0, 1.0)[..., None]
        fat_col = np.array([225.0, 190.0, 95.0]) * (0.85 + 0.15 * n[..., None])
        img = img * (1 - mask) + fat_col * mask
    canvas = np.zeros((size, size), np.float32)
    for _ in range(vessels):
        _vessel(rng, canvas, size, width=rng.uniform(2.0, 4.5) * size / 512)
    canvas = cv2.GaussianBlur(canvas, (0, 0), 1.0)[..., None].clip(0.0, 1.0)
    vessel_col = np.array([85.0, 10.0, 30.0])
    img = img * (1 - 0.8 * canvas) + vessel_col * 0.8 * canvas
    return img.clip(0, 255).astype(np.uint8)


def _vessel(rng: np.random.Generator, canvas: np.ndarray, size: int, depth: int = 0,
            start: np.ndarray | None = None, heading: float | None = None, width: float | None = None) -> None:
    """Draw one branching vessel as a random walk with thinning branches."""
    p = rng.random(2) * size if start is None else start.copy()
    a = rng.random() * 2 * np.pi if heading is None else heading
    w = rng.uniform(2.0, 4.5) if width is None else width
    steps = int(rng.integers(15, 40))
    for _ in range(steps):
        a += rng.normal(0.0, 0.25)
        q = p + 6.0 * np.array([np.cos(a), np.sin(a)])
        cv2.line(canvas, tuple(int(c) for c in p), tuple(int(c) for c in q), 1.0, max(1, int(round(w))),
                 lineType=cv2.LINE_AA)
        p = q
        if depth < 2 and rng.random() < 0.08:
            _vessel(rng, canvas, size, depth + 1, p, a + rng.choice([-1, 1]) * rng.uniform(0.4, 1.0), w * 0.6)
        w = max(1.0, w * 0.985)
