"""Optical effects of a laparoscope on a rendered frame, each switchable, and domain randomization.

Effects (applied in this order to the colour image; depth and segmentation stay exact):

- **specular highlights** — glints of the scope light on wet tissue: Blinn–Phong with the
  light at the lens (so the half vector is the viewing ray), ``strength·(n·v)^exponent``
  on wet patches, with normals ``n`` from the depth map (MuJoCo's own specular term is
  too faint under a single spotlight to show as glints);
- **defocus** — a fixed-focus scope is sharp at ``d_foc``; a pixel whose surface lies at
  depth ``d`` is blurred with a Gaussian of σ = ``strength·|1/d − 1/d_foc|`` px (the
  thin-lens model of :func:`scopepilot.vision.sharpness.blur_sigma`), so the image-based
  definition control can be exercised on rendered frames;
- **motion blur** — a line kernel along the image motion ``(du, dv)`` px of one exposure;
- **smoke / haze** — cautery smoke: a veil of ``smoke_colour`` whose opacity grows with
  depth as ``1 − exp(−density·d)``, modulated by a smooth random pattern;
- **sensor noise** — Gaussian read noise plus signal-dependent shot noise.

Random effects draw from the ``rng`` passed in, so a seeded caller gets the same image.
"""

from __future__ import annotations

import math

import cv2
import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from scopepilot.camera.pinhole import PinholeCamera
from scopepilot.render.scene import EndoscopeScene
from scopepilot.render.texture import organ_texture
from scopepilot.vision.sharpness import blur_sigma


class OpticsConfig(BaseModel):
    """Which effects are on, and how strong (SI units; blur in px)."""

    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)  # NaN/inf refused, naming the field

    specular: bool = True
    specular_strength: float = Field(0.8, ge=0.0, le=2.0)
    specular_exponent: float = Field(80.0, gt=0.0)
    wet_fraction: float = Field(0.35, ge=0.0, le=1.0, description="share of the tissue that glints")
    defocus: bool = False
    d_foc: float = Field(0.07, gt=0.0, description="focus distance (m)")
    defocus_strength: float = Field(0.25, ge=0.0, description="σ per unit |1/d − 1/d_foc| (px·m)")
    defocus_levels: int = Field(6, ge=2, le=32, description="blur levels composited per frame")
    motion_blur: bool = False
    motion_px: tuple[float, float] = (0.0, 0.0)
    smoke: bool = False
    smoke_density: float = Field(8.0, ge=0.0, description="opacity rate (1/m)")
    smoke_colour_bgr: tuple[int, int, int] = (205, 210, 215)

    @property
    def needs_depth(self) -> bool:
        """Whether an effect reads the depth map (highlights, defocus, smoke)."""
        return self.specular or self.defocus or self.smoke
    noise: bool = False
    noise_sigma: float = Field(3.0, ge=0.0, description="read noise (grey levels)")
    shot_noise: float = Field(0.6, ge=0.0, description="shot noise: σ = shot·√(level) (grey levels)")


def specular_highlights(bgr: np.ndarray, depth: np.ndarray, camera: PinholeCamera, strength: float, exponent: float,
                        wet_fraction: float, rng: np.random.Generator | None, tissue: np.ndarray | None = None
                        ) -> np.ndarray:
    """Add glints ``255·strength·max(0, n·v)^exponent`` on wet patches (see the module docstring).

    ``tissue`` (bool mask) limits them to the tissue; the wet pattern is drawn from ``rng``
    (a fixed pattern when ``rng`` is None).
    """
    H, W = depth.shape
    finite = np.isfinite(depth)
    z = np.where(finite, depth, 0.0).astype(np.float64)
    u, v = np.meshgrid(np.arange(W, dtype=np.float64), np.arange(H, dtype=np.float64))
    P = camera.backproject(np.stack([u, v], axis=-1), z)
    du = np.gradient(P, axis=1)
    dv = np.gradient(P, axis=0)
    n = np.cross(du, dv)
    n /= np.linalg.norm(n, axis=-1, keepdims=True) + 1e-12
    view = -P / (np.linalg.norm(P, axis=-1, keepdims=True) + 1e-12)
    cos = np.abs(np.sum(n * view, axis=-1))
    gen = rng if rng is not None else np.random.default_rng(0)
    coarse = gen.random((12, 16)).astype(np.float32)
    wet_noise = cv2.resize(coarse, (W, H), interpolation=cv2.INTER_CUBIC)
    level = np.quantile(wet_noise, 1.0 - wet_fraction) if wet_fraction > 0 else np.inf
    wet = np.clip((wet_noise - level) / 0.05, 0.0, 1.0)
    glint = 255.0 * strength * cos**exponent * wet * finite
    if tissue is not None:
        glint = glint * tissue
    out = bgr.astype(np.float32) + glint[..., None].astype(np.float32)
    return out.clip(0, 255).astype(np.uint8)


def defocus(bgr: np.ndarray, depth: np.ndarray, d_foc: float, strength: float, levels: int = 6) -> np.ndarray:
    """Depth-dependent Gaussian defocus: σ(d) = ``strength·|1/d − 1/d_foc|`` px per pixel.

    The σ range of the frame is cut into ``levels`` levels; each pixel blends the two
    blurred copies whose σ bracket its own (linear in σ), so blur varies smoothly with depth.
    Pixels without a surface (``depth = inf``) take the largest σ of the frame.
    """
    finite = np.isfinite(depth) & (depth > 0)
    if not finite.any():
        return bgr.copy()
    inv = np.where(finite, 1.0 / np.where(finite, depth, 1.0), 0.0)
    sigma = strength * np.abs(inv - 1.0 / d_foc)
    sigma = np.where(finite, sigma, sigma[finite].max())
    s_max = float(sigma.max())
    if s_max < 0.05:
        return bgr.copy()
    grid = np.linspace(float(sigma.min()), s_max, levels)
    img = bgr.astype(np.float32)
    stack = []
    for s in grid:
        if s < 0.05:
            stack.append(img)
        else:
            k = 2 * int(math.ceil(3 * s)) + 1
            stack.append(cv2.GaussianBlur(img, (k, k), sigmaX=s, sigmaY=s))
    pos = np.interp(sigma, grid, np.arange(levels))
    lo = np.clip(np.floor(pos).astype(int), 0, levels - 2)
    w = (pos - lo)[..., None].astype(np.float32)
    out = np.zeros_like(img)
    for j in range(levels - 1):
        sel = (lo == j)[..., None]
        out += np.where(sel, stack[j] * (1 - w) + stack[j + 1] * w, 0.0)
    return out.clip(0, 255).astype(np.uint8)


def defocus_sigma(depth: float, d_foc: float, strength: float) -> float:
    """σ (px) of a surface at ``depth`` (m): the model :func:`defocus` applies per pixel."""
    return blur_sigma(depth, d_foc, strength)


def motion_blur(bgr: np.ndarray, du: float, dv: float) -> np.ndarray:
    """Average along the image motion ``(du, dv)`` px of one exposure (a line kernel)."""
    length = math.hypot(du, dv)
    if length < 0.5:
        return bgr.copy()
    n = 2 * int(math.ceil(length / 2)) + 1
    kernel = np.zeros((n, n), np.float32)
    c = n // 2
    for s in np.linspace(-0.5, 0.5, 4 * n):
        kernel[int(round(c + s * dv)), int(round(c + s * du))] += 1.0
    kernel /= kernel.sum()
    return cv2.filter2D(bgr, -1, kernel, borderType=cv2.BORDER_REFLECT)


def smoke(bgr: np.ndarray, depth: np.ndarray, density: float, colour_bgr, rng: np.random.Generator) -> np.ndarray:
    """Blend towards the smoke colour with opacity ``(1 − e^{−density·d})·pattern``."""
    H, W = depth.shape
    d = np.where(np.isfinite(depth), depth, np.nanmax(np.where(np.isfinite(depth), depth, 0.0)) + 0.05)
    coarse = rng.random((4, 5)).astype(np.float32)
    pattern = 0.4 + 0.6 * cv2.resize(coarse, (W, H), interpolation=cv2.INTER_CUBIC).clip(0, 1)
    alpha = ((1.0 - np.exp(-density * d)) * pattern)[..., None]
    out = bgr.astype(np.float32) * (1 - alpha) + np.asarray(colour_bgr, np.float32) * alpha
    return out.clip(0, 255).astype(np.uint8)


def sensor_noise(bgr: np.ndarray, sigma: float, shot: float, rng: np.random.Generator) -> np.ndarray:
    """Add read noise ``N(0, σ²)`` and shot noise ``N(0, shot²·level)`` (grey levels)."""
    img = bgr.astype(np.float32)
    std = np.sqrt(sigma**2 + shot**2 * img)
    return (img + rng.standard_normal(img.shape).astype(np.float32) * std).clip(0, 255).astype(np.uint8)


def apply_optics(bgr: np.ndarray, depth: np.ndarray, cfg: OpticsConfig, rng: np.random.Generator | None,
                 camera: PinholeCamera | None = None, tissue: np.ndarray | None = None) -> np.ndarray:
    """The effects of ``cfg`` on one colour image; ``camera`` is needed for the specular highlights.

    ``tissue`` (bool mask of tissue pixels) keeps the glints off the instruments.
    """
    out = bgr
    if cfg.specular:
        if camera is None:
            raise ValueError("optics.specular: the highlights need the camera intrinsics (pass camera=...)")
        out = specular_highlights(out, depth, camera, cfg.specular_strength, cfg.specular_exponent, cfg.wet_fraction,
                                  rng, tissue)
    if cfg.defocus:
        out = defocus(out, depth, cfg.d_foc, cfg.defocus_strength, cfg.defocus_levels)
    if cfg.motion_blur:
        out = motion_blur(out, *cfg.motion_px)
    if cfg.smoke:
        out = smoke(out, depth, cfg.smoke_density, cfg.smoke_colour_bgr, rng)
    if cfg.noise:
        out = sensor_noise(out, cfg.noise_sigma, cfg.shot_noise, rng)
    return out


def randomize_domain(scene: EndoscopeScene, rng: np.random.Generator) -> None:
    """Domain randomization for training data: tissue texture and colour, light, metal colour, haze.

    Changes the model in place; call the renderer's ``upload_texture()`` afterwards.
    """
    m = scene.model
    size = int(m.tex_width[scene.texture_id])
    scene.set_texture(organ_texture(int(rng.integers(0, 2**31 - 1)), size, hue_shift=float(rng.uniform(-1, 1)),
                                    fat=float(rng.uniform(0.0, 0.45)), vessels=int(rng.integers(4, 25))))
    light = 0
    m.light_diffuse[light] = rng.uniform(1.0, 1.7) * np.array([1.0, rng.uniform(0.9, 1.0), rng.uniform(0.8, 1.0)])
    a0, a1, a2 = scene.config.light_attenuation
    m.light_attenuation[light] = [a0 * rng.uniform(0.6, 1.6), a1, a2 * rng.uniform(0.5, 1.6)]
    m.light_cutoff[light] = rng.uniform(40.0, 70.0)
    grey = rng.uniform(0.55, 0.85)
    for name in ("metal",):
        mid = _material(scene, name)
        m.mat_rgba[mid, :3] = grey * np.array([1.0, rng.uniform(0.97, 1.03), rng.uniform(0.97, 1.08)])
        m.mat_specular[mid] = rng.uniform(0.5, 1.0)
    m.mat_specular[scene.tissue_material] = rng.uniform(0.0, 0.6)
    m.vis.rgba.haze[:3] = rng.uniform(0.02, 0.2, 3) * np.array([1.0, 0.3, 0.3])


def _material(scene: EndoscopeScene, name: str) -> int:
    import mujoco

    return mujoco.mj_name2id(scene.model, mujoco.mjtObj.mjOBJ_MATERIAL, name)
