"""A small generator of labelled laparoscopic-looking images (test and training assets).

Grey metallic instrument shafts with jaws on a reddish, tissue-like background, with
known tip boxes and known tip barycenters. Deterministic for a given seed. This is
deliberately small and separate from the rendered simulator (``scopepilot.sim``): it
exists so that the perception path can be trained and tested without downloads.

Ground truth per instrument
---------------------------
- ``box``: the tip region (jaws plus a short piece of shaft), ``(u, v, w, h)`` px.
- ``tip_uv``: centroid (image moments) of the pixels of this instrument inside its box,
  i.e. exactly what Algorithm B should find when it segments the metal.
- ``apex_uv``: the jaw apex (far end of the instrument).
- ``clean``: no other instrument's metal inside the box (where it is, Algorithm B
  segments both, as the seed's algorithm does, and ``tip_uv`` is not what it finds).

Classes: 0 ``grasper`` (blunt, parallel jaws, dark ring on the shaft) and
1 ``scissors`` (long pointed blades), the two classes of seed 001 Table II's head.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

CLASS_NAMES: tuple[str, ...] = ("grasper", "scissors")


@dataclass(frozen=True)
class InstrumentTruth:
    """Ground truth of one rendered instrument (pixels)."""

    class_id: int
    box: tuple[float, float, float, float]
    tip_uv: tuple[float, float]
    apex_uv: tuple[float, float]
    clean: bool = True

    @property
    def class_name(self) -> str:
        return CLASS_NAMES[self.class_id]


@dataclass
class SyntheticFrame:
    """A generated image and its labels."""

    image: np.ndarray
    instruments: list[InstrumentTruth] = field(default_factory=list)


def _tissue(rng: np.random.Generator, width: int, height: int) -> np.ndarray:
    """Reddish background with smooth low-frequency shading, vessels and a few highlights."""
    base = np.array([rng.uniform(35, 60), rng.uniform(40, 65), rng.uniform(130, 180)])
    coarse = rng.normal(0.0, 1.0, size=(6, 8, 1)).astype(np.float32)
    shade = cv2.resize(coarse, (width, height), interpolation=cv2.INTER_CUBIC)[..., None]
    img = base[None, None, :] * (1.0 + 0.08 * shade)
    img = np.clip(img, 0, 255).astype(np.uint8)
    for _ in range(rng.integers(2, 6)):  # dark vessels
        pts = np.cumsum(rng.normal(0, 40, size=(6, 2)), axis=0) + rng.uniform([0, 0], [width, height])
        colour = (float(base[0] * 0.5), float(base[1] * 0.4), float(base[2] * 0.6))
        cv2.polylines(img, [pts.astype(np.int32)], False, colour, int(rng.integers(2, 6)), cv2.LINE_AA)
    for _ in range(rng.integers(0, 5)):  # small specular highlights (wet tissue)
        c = (int(rng.uniform(0, width)), int(rng.uniform(0, height)))
        ax = (int(rng.integers(1, 5)), int(rng.integers(1, 3)))
        cv2.ellipse(img, c, ax, float(rng.uniform(0, 180)), 0, 360, (235, 240, 250), -1, cv2.LINE_AA)
    return img


def _instrument_polygons(
    rng: np.random.Generator, class_id: int, entry: np.ndarray, apex: np.ndarray, width_px: float
) -> tuple[list[np.ndarray], list[np.ndarray], np.ndarray]:
    """Shaft and jaw polygons of one instrument; returns (shaft, jaws, jaw_base)."""
    axis = apex - entry
    axis /= np.linalg.norm(axis)
    normal = np.array([-axis[1], axis[0]])
    jaw_len = rng.uniform(22, 34) if class_id == 0 else rng.uniform(30, 44)
    base = apex - jaw_len * axis
    half = width_px / 2
    shaft = np.array([entry + half * normal, base + half * normal, base - half * normal, entry - half * normal])
    opening = math.radians(rng.uniform(0, 30))
    jaws = []
    for sign in (1.0, -1.0):
        # each jaw is rotated about the hinge (jaw base) by ±opening/2
        c, s = math.cos(sign * opening / 2), math.sin(sign * opening / 2)
        d = np.array([c * axis[0] - s * axis[1], s * axis[0] + c * axis[1]])
        n = np.array([-d[1], d[0]])
        off = sign * half * 0.5 * normal
        if class_id == 0:  # blunt jaw: a rectangle of half the shaft width
            w = half * 0.9
            jaw = np.array([base + off + n * w / 2, base + off + n * w / 2 + d * jaw_len,
                            base + off - n * w / 2 + d * jaw_len, base + off - n * w / 2])
        else:  # scissors blade: a triangle that tapers to a point
            w = half * 0.95
            jaw = np.array([base + off + n * w / 2, base + off + d * jaw_len * 1.05, base + off - n * w / 2])
        jaws.append(jaw)
    return [shaft], jaws, base


def render_frame(
    seed: int,
    width: int = 640,
    height: int = 480,
    n_instruments: int | None = None,
    gain: float | None = None,
    noise_sigma: float = 3.0,
) -> SyntheticFrame:
    """Render one labelled frame.

    Parameters
    ----------
    seed : int
        Random seed; the same seed gives the same image and labels.
    width, height : int
        Image size in pixels.
    n_instruments : int, optional
        1–3 instruments; random when omitted.
    gain : float, optional
        Global illumination factor (1 = nominal); random in [0.6, 1.05] when omitted.
        Low gains darken the metal below a fixed threshold (the case for Otsu).
    noise_sigma : float
        Standard deviation of additive Gaussian sensor noise (grey levels).

    Returns
    -------
    SyntheticFrame
    """
    rng = np.random.default_rng(seed)
    n = int(rng.integers(1, 4)) if n_instruments is None else int(n_instruments)
    if not 1 <= n <= 3:
        raise ValueError(f"synthetic: n_instruments must be 1..3, got {n}")
    img = _tissue(rng, width, height).astype(np.float32)
    owner = np.full((height, width), -1, dtype=np.int16)  # which instrument owns each pixel
    metas = []
    apexes: list[np.ndarray] = []
    for k in range(n):
        class_id = int(rng.integers(0, len(CLASS_NAMES)))
        for _ in range(50):  # keep tips apart so that boxes do not overlap much
            apex = rng.uniform([60, 60], [width - 60, height - 60])
            if all(np.linalg.norm(apex - a) > 110 for a in apexes):
                break
        apexes.append(apex)
        ang = rng.uniform(0, 2 * math.pi)
        entry = apex + 900 * np.array([math.cos(ang), math.sin(ang)])  # from outside the image
        width_px = rng.uniform(16, 26)
        shafts, jaws, base = _instrument_polygons(rng, class_id, entry, apex, width_px)
        grey = rng.uniform(160, 210)
        mask = np.zeros((height, width), np.uint8)
        for poly in shafts + jaws:
            cv2.fillPoly(mask, [np.round(poly).astype(np.int32)], 255, cv2.LINE_8)
        # shading across the shaft: brighter stripe along the axis (cylindrical metal)
        yy, xx = np.mgrid[0:height, 0:width]
        axis = (apex - entry) / np.linalg.norm(apex - entry)
        normal = np.array([-axis[1], axis[0]])
        across = np.abs((xx - apex[0]) * -axis[1] + (yy - apex[1]) * axis[0]) / (width_px / 2)
        shade = grey * (1.05 - 0.15 * np.clip(across, 0, 1) ** 2)
        colour = np.stack([shade * 1.02, shade, shade * 0.97], axis=-1)
        m = mask > 0
        img[m] = colour[m]
        owner[m] = k  # later instruments occlude earlier ones
        if class_id == 0:  # dark insulating ring just behind the jaws: a grasper cue
            ring = np.zeros_like(mask)
            # a collar 6–22 px behind the hinge; the tip box ends inside it (see below)
            hw = width_px / 2 + 1
            collar = np.array([base - axis * 6 + hw * normal, base - axis * 22 + hw * normal,
                               base - axis * 22 - hw * normal, base - axis * 6 - hw * normal])
            cv2.fillPoly(ring, [np.round(collar).astype(np.int32)], 255, cv2.LINE_8)
            r = (ring > 0) & m
            img[r] = (40.0, 40.0, 45.0)
            owner[r] = -1  # dark, not metal: not part of the segmented tip
        metas.append((class_id, apex, base, axis, jaws))

    g = rng.uniform(0.6, 1.05) if gain is None else float(gain)
    img = img * g + rng.normal(0.0, noise_sigma, size=img.shape)
    image = np.clip(img, 0, 255).astype(np.uint8)

    truths = []
    for k, (class_id, apex, base, axis, jaws) in enumerate(metas):
        # the tip region: jaws plus the hinge, ending 10 px behind it (inside a grasper's collar)
        pts = np.vstack(jaws + [base[None, :] - axis[None, :] * 10])
        x1, y1 = np.floor(pts.min(axis=0)) - 3
        x2, y2 = np.ceil(pts.max(axis=0)) + 3
        x1, y1 = max(0.0, x1), max(0.0, y1)
        x2, y2 = min(float(width), x2), min(float(height), y2)
        box = ((x1 + x2) / 2, (y1 + y2) / 2, x2 - x1, y2 - y1)
        crop = owner[int(y1):int(y2), int(x1):int(x2)]
        sub = (crop == k).astype(np.uint8)
        clean = not bool(np.any((crop >= 0) & (crop != k)))
        mom = cv2.moments(sub, binaryImage=True)
        if mom["m00"] > 0:
            tip = (x1 + mom["m10"] / mom["m00"], y1 + mom["m01"] / mom["m00"])
        else:
            tip = (box[0], box[1])
        truths.append(InstrumentTruth(class_id, box, (float(tip[0]), float(tip[1])), (float(apex[0]), float(apex[1])), clean))
    return SyntheticFrame(image=image, instruments=truths)


def write_yolo_dataset(out_dir: str | Path, n_train: int, n_val: int, seed: int = 0) -> Path:
    """Write an Ultralytics/YOLO dataset of generated frames and return its ``data.yaml``.

    Layout: ``images/{train,val}/*.png``, ``labels/{train,val}/*.txt`` (normalized
    ``class cx cy w h``), ``data.yaml``. Train and val use disjoint seeds.
    """
    out = Path(out_dir)
    for split, count, offset in (("train", n_train, 0), ("val", n_val, 1_000_000)):
        (out / "images" / split).mkdir(parents=True, exist_ok=True)
        (out / "labels" / split).mkdir(parents=True, exist_ok=True)
        for i in range(count):
            frame = render_frame(seed * 10_000_000 + offset + i)
            h, w = frame.image.shape[:2]
            name = f"{split}_{i:05d}"
            cv2.imwrite(str(out / "images" / split / f"{name}.png"), frame.image)
            lines = [
                f"{t.class_id} {t.box[0] / w:.6f} {t.box[1] / h:.6f} {t.box[2] / w:.6f} {t.box[3] / h:.6f}"
                for t in frame.instruments
            ]
            (out / "labels" / split / f"{name}.txt").write_text("\n".join(lines) + "\n")
    names = "\n".join(f"  {i}: {n}" for i, n in enumerate(CLASS_NAMES))
    yaml_path = out / "data.yaml"
    yaml_path.write_text(f"path: {out.resolve()}\ntrain: images/train\nval: images/val\nnames:\n{names}\n")
    return yaml_path
