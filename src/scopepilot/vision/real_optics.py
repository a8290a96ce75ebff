"""Training augmentations for real laparoscopic optics, applied to every training image.

Real frames differ from renders and from each other in ways a detector must ignore, and
the shipped render-trained detector failed on real surgery mostly by putting tips on the
specular glints of wet tissue. Each effect below is drawn independently per image:

- **specular glints**: small saturated white ellipses with a soft halo, on tissue as well as
  on metal, so a glint alone is no evidence of an instrument;
- **smoke**: low-frequency white haze (electrocautery), lowering contrast;
- **blood**: dark red blobs (bleeding, a soiled lens), partly over instruments;
- **blur**: Gaussian (defocus) or linear motion blur;
- **colour and exposure**: per-channel gain, gamma and white balance of other scope heads;
- **circular border**: the black outside the round field of a scope's optics, occluding
  whatever lies beyond its radius (boxes stay; the jaws may be half hidden there).

The boxes are unchanged: every effect is photometric or occludes in place. Use
:class:`RealOpticsTransform` in an Ultralytics training pipeline (``scopepilot train
--real-optics``), or :func:`augment` on a BGR image.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np


@dataclass(frozen=True)
class RealOpticsConfig:
    """Probability of each effect per image (0 turns it off)."""

    glints: float = 0.6
    smoke: float = 0.25
    blood: float = 0.25
    blur: float = 0.3
    colour: float = 0.6
    circular_border: float = 0.3


def _glints(img: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    h, w = img.shape[:2]
    layer = np.zeros((h, w), np.float32)
    for _ in range(int(rng.integers(3, 30))):
        centre = (int(rng.integers(0, w)), int(rng.integers(0, h)))
        axes = (int(rng.integers(1, max(2, w // 60))), int(rng.integers(1, max(2, h // 80))))
        cv2.ellipse(layer, centre, axes, float(rng.uniform(0, 180)), 0, 360, 1.0, -1)
    halo = cv2.GaussianBlur(layer, (0, 0), sigmaX=max(1.0, w / 400))
    alpha = np.clip(layer + 0.6 * halo, 0, 1)[..., None]
    return (img * (1 - alpha) + 255 * alpha).astype(np.uint8)


def _smoke(img: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    h, w = img.shape[:2]
    coarse = rng.random((max(2, h // 64), max(2, w // 64))).astype(np.float32)
    haze = cv2.resize(coarse, (w, h), interpolation=cv2.INTER_CUBIC)
    haze = np.clip(haze, 0, 1) * float(rng.uniform(0.2, 0.6))
    return (img * (1 - haze[..., None]) + 230 * haze[..., None]).astype(np.uint8)


def _blood(img: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    h, w = img.shape[:2]
    mask = np.zeros((h, w), np.float32)
    for _ in range(int(rng.integers(1, 5))):
        centre = (int(rng.integers(0, w)), int(rng.integers(0, h)))
        axes = (int(rng.integers(w // 40, w // 8)), int(rng.integers(h // 40, h // 8)))
        cv2.ellipse(mask, centre, axes, float(rng.uniform(0, 180)), 0, 360, 1.0, -1)
    mask = cv2.GaussianBlur(mask, (0, 0), sigmaX=max(1.0, w / 200))[..., None] * float(rng.uniform(0.5, 0.9))
    colour = np.array([rng.uniform(5, 25), rng.uniform(5, 20), rng.uniform(60, 130)], np.float32)  # BGR dark red
    return (img * (1 - mask) + colour * mask).astype(np.uint8)


def _blur(img: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    if rng.random() < 0.5:
        return cv2.GaussianBlur(img, (0, 0), sigmaX=float(rng.uniform(0.8, 3.0)))
    length = int(rng.integers(3, 12))
    kernel = np.zeros((length, length), np.float32)
    kernel[length // 2, :] = 1.0 / length
    rot = cv2.getRotationMatrix2D((length / 2 - 0.5, length / 2 - 0.5), float(rng.uniform(0, 180)), 1.0)
    kernel = cv2.warpAffine(kernel, rot, (length, length))
    return cv2.filter2D(img, -1, kernel / max(kernel.sum(), 1e-6))


def _colour(img: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    gain = rng.uniform(0.75, 1.25, 3).astype(np.float32) * float(rng.uniform(0.6, 1.4))
    gamma = float(rng.uniform(0.7, 1.4))
    out = np.clip((img.astype(np.float32) / 255.0) ** gamma * gain, 0, 1)
    return (out * 255).astype(np.uint8)


def _circular_border(img: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    h, w = img.shape[:2]
    radius = 0.5 * math.hypot(w, h) * float(rng.uniform(0.6, 0.95))
    yy, xx = np.ogrid[:h, :w]
    cx, cy = w / 2 + rng.uniform(-0.05, 0.05) * w, h / 2 + rng.uniform(-0.05, 0.05) * h
    outside = (xx - cx) ** 2 + (yy - cy) ** 2 > radius**2
    out = img.copy()
    out[outside] = (rng.integers(0, 12, 3)).astype(np.uint8)
    return out


_EFFECTS = (("glints", _glints), ("smoke", _smoke), ("blood", _blood), ("blur", _blur), ("colour", _colour),
            ("circular_border", _circular_border))


def augment(img_bgr: np.ndarray, rng: np.random.Generator, cfg: RealOpticsConfig = RealOpticsConfig()) -> np.ndarray:
    """``img_bgr`` (H, W, 3 uint8) with each effect of ``cfg`` applied with its probability."""
    out = img_bgr
    for name, effect in _EFFECTS:
        if rng.random() < getattr(cfg, name):
            out = effect(out, rng)
    return out


class RealOpticsTransform:
    """An Ultralytics pipeline step (``labels["img"]`` in, out) applying :func:`augment`."""

    def __init__(self, cfg: RealOpticsConfig = RealOpticsConfig(), seed: int = 0) -> None:
        self.cfg = cfg
        self.rng = np.random.default_rng(seed)

    def __call__(self, labels: dict) -> dict:
        labels["img"] = augment(np.ascontiguousarray(labels["img"]), self.rng, self.cfg)
        return labels


def install(trainer, cfg: RealOpticsConfig = RealOpticsConfig(), seed: int = 0) -> None:
    """Add :class:`RealOpticsTransform` before the final ``Format`` step of the trainer's training set.

    Called from the ``on_pretrain_routine_end`` callback. The data set rebuilds its pipeline
    when mosaic closes for the last epochs, so its ``build_transforms`` is wrapped to add the
    step again each time.
    """
    dataset = trainer.train_loader.dataset
    step = RealOpticsTransform(cfg, seed)
    build = dataset.build_transforms

    def with_optics(hyp=None):
        pipeline = build(hyp)
        pipeline.transforms.insert(len(pipeline.transforms) - 1, step)
        return pipeline

    dataset.build_transforms = with_optics
    dataset.transforms.transforms.insert(len(dataset.transforms.transforms) - 1, step)
    trainer.train_loader.reset()
