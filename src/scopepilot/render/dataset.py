"""Rendered YOLO data sets of instrument tips: boxes, keypoints with visibility, a split and a preview.

Layout of ``out/``::

    images/{train,val}/00000.jpg     the rendered (and, with randomization, degraded) views
    labels/{train,val}/00000.txt     YOLO detection rows ``class cx cy w h`` (normalized), what
                                     ``scopepilot train`` / Ultralytics detect read
    keypoints/{train,val}/00000.txt  YOLO-pose rows ``class cx cy w h kx ky v`` (v: 0 outside
                                     the image, 1 hidden by tissue or an instrument, 2 visible)
    meta/00000.json                  every tip (boxed or not): pixel, depth, visibility, lens pose
    data.yaml                        Ultralytics data file (detection); data-pose.yaml for pose
    dataset.json                     the config, counts and visibility statistics
    preview.png                      a mosaic of the first frames with boxes and keypoints

Frame ``k`` draws everything from ``numpy.random.default_rng([seed, k])``: the same seed
gives the same data set, and frames can be rendered in any order or in parallel.

Viewpoints: the lens is placed on a ray from the RCM within ``tilt_deg`` of the direction
to the instruments' mean tip, at an insertion drawn from ``insertion``, with a roll within
``roll_deg`` of the scenario's ψ_ref; the instruments are at a random time of their
trajectories plus a random offset of up to ``tip_jitter`` (kept above the tissue).

[R] Geometry randomization (off by default; ``--vary-geometry``, :data:`VARY_GEOMETRY`): every
tip of a frame moved together by up to ``tip_shift`` (sideways, up or down), and the trocars
turned about the RCM by up to ``trocar_spin_deg`` and moved in or out by up to
``trocar_radius_jitter``, so that one scenario shows the instruments at many places and
angles relative to the scope, not only where its trajectories put them.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Callable

import cv2
import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from scopepilot.render.labels import TipLabel, tip_labels
from scopepilot.render.optics import OpticsConfig, apply_optics, randomize_domain
from scopepilot.render.renderer import EndoscopeRenderer
from scopepilot.render.scene import CLASS_NAMES, EndoscopeScene, SceneConfig
from scopepilot.sim.scenario import Scenario


class DatasetConfig(BaseModel):
    """What to render (SI units)."""

    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)  # NaN/inf refused, naming the field

    frames: int = Field(100, ge=1, le=1_000_000)
    seed: int = 0
    val_fraction: float = Field(0.2, ge=0.0, lt=1.0)
    tilt_deg: float = Field(12.0, ge=0.0, le=45.0)
    insertion: tuple[float, float] = (0.06, 0.12)
    roll_deg: float = Field(30.0, ge=0.0, le=180.0)
    tip_jitter: float = Field(0.012, ge=0.0)
    tip_shift: tuple[float, float] = Field(
        (0.0, 0.0), description="geometry randomization: every tip moved together by up to [0] m sideways "
                                "and [1] m up or down (kept above the tissue); (0, 0) = the scenario's places")
    trocar_spin_deg: float = Field(0.0, ge=0.0, le=180.0, description="geometry randomization: the trocar "
                                   "fan turned about the vertical through the RCM by up to this angle")
    trocar_radius_jitter: float = Field(0.0, ge=0.0, lt=1.0, description="geometry randomization: each "
                                        "trocar's distance from the RCM scaled by 1 ± up to this fraction")
    randomize: bool = True
    randomize_every: int = Field(8, ge=1, description="frames between new textures and lights")
    jpeg_quality: int = Field(92, ge=50, le=100)
    preview_frames: int = Field(16, ge=0, le=64)
    scene: SceneConfig = Field(default_factory=SceneConfig)


#: ``--vary-geometry`` of ``scopepilot dataset render``: chosen from what a laparoscopic
#: set-up varies (where the instruments work relative to the scope's trocar, where their
#: own trocars are), not from any validation scene
VARY_GEOMETRY = dict(tip_shift=(0.04, 0.03), trocar_spin_deg=60.0, trocar_radius_jitter=0.3)


def sample_geometry(scenario: Scenario, cfg: DatasetConfig, trocars: np.ndarray,
                    rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Geometry randomization of one frame: a common tip shift (3,) (m) and the trocars (N, 3) (m).

    Returns no shift and ``trocars`` unchanged when ``cfg`` asks for none, without drawing
    from ``rng``.
    """
    lateral, vertical = cfg.tip_shift
    shift = np.zeros(3)
    if lateral > 0.0 or vertical > 0.0:
        r, a = lateral * math.sqrt(rng.random()), rng.uniform(0.0, 2.0 * math.pi)  # uniform on the disc
        shift = np.array([r * math.cos(a), r * math.sin(a), rng.uniform(-vertical, vertical)])
    if cfg.trocar_spin_deg == 0.0 and cfg.trocar_radius_jitter == 0.0:
        return shift, trocars
    rcm = np.asarray(scenario.rcm, float)
    spin = math.radians(cfg.trocar_spin_deg) * rng.uniform(-1.0, 1.0)
    c, s = math.cos(spin), math.sin(spin)
    off = trocars - rcm
    scale = 1.0 + cfg.trocar_radius_jitter * rng.uniform(-1.0, 1.0, len(trocars))
    xy = np.stack([c * off[:, 0] - s * off[:, 1], s * off[:, 0] + c * off[:, 1]], axis=1) * scale[:, None]
    return shift, rcm + np.column_stack([xy, off[:, 2]])


def sample_view(scenario: Scenario, cfg: DatasetConfig, rng: np.random.Generator,
                shift: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray, float]:
    """A random lens pose ``base_T_cam``, tip positions ``(N, 3)`` (m) and trajectory time (s).

    ``shift`` (3,) (m) moves every tip before the tissue clearance is applied
    (:func:`sample_geometry`)."""
    t = float(rng.uniform(0.0, scenario.duration))
    tips = np.stack([inst.trajectory.positions(np.array([t]))[0] for inst in scenario.instruments])
    tips = tips + rng.uniform(-cfg.tip_jitter, cfg.tip_jitter, tips.shape)
    if shift is not None:
        tips = tips + shift
    tissue = scenario.tissue
    rcm = np.asarray(scenario.rcm, float)
    clearance = 0.003 + 0.5 * cfg.scene.jaw_length  # the jaws' apex 3 mm above the tissue at least
    for i in range(len(tips)):
        down = -np.asarray(getattr(tissue, "normal", (0.0, 0.0, 1.0)))
        depth_below = tissue.distance_along(tips[i] - 0.2 * down, down) - 0.2
        if depth_below < clearance:
            tips[i] = tips[i] + (depth_below - clearance) * down
    axis = tips.mean(axis=0) - rcm
    axis /= np.linalg.norm(axis)
    tilt = math.radians(cfg.tilt_deg) * math.sqrt(rng.random())
    perp = np.cross(axis, rng.standard_normal(3))
    perp /= np.linalg.norm(perp)
    direction = math.cos(tilt) * axis + math.sin(tilt) * perp
    lo, hi = cfg.insertion
    # the lens stays at least 15 mm above the nearest tip along the shaft
    along = float(np.min((tips - rcm) @ direction))
    l = float(rng.uniform(lo, max(lo, min(hi, along - 0.015))))
    psi = scenario.psi_ref + math.radians(cfg.roll_deg) * float(rng.uniform(-1, 1))
    geo = scenario.geometry()
    base_T_cam = geo.lens_state(geo.flange_pose(rcm + l * direction, psi)).base_T_cam
    return base_T_cam, tips, t


def _random_optics(rng: np.random.Generator, d_typ: float) -> OpticsConfig:
    return OpticsConfig(
        specular=bool(rng.random() < 0.6), specular_strength=float(rng.uniform(0.3, 1.0)),
        wet_fraction=float(rng.uniform(0.1, 0.5)),
        defocus=bool(rng.random() < 0.5), d_foc=float(d_typ * rng.uniform(0.6, 1.6)),
        defocus_strength=float(rng.uniform(0.05, 0.25)), defocus_levels=4,
        motion_blur=bool(rng.random() < 0.2), motion_px=(float(rng.normal(0, 5)), float(rng.normal(0, 5))),
        smoke=bool(rng.random() < 0.2), smoke_density=float(rng.uniform(2.0, 10.0)),
        noise=bool(rng.random() < 0.5), noise_sigma=float(rng.uniform(0.5, 4.0)),
    )


def yolo_rows(labels: list[TipLabel], width: int, height: int) -> tuple[list[str], list[str]]:
    """Detection rows and pose rows (normalized to the image size) of the boxed tips."""
    det, pose = [], []
    for lab in labels:
        if lab.box is None:
            continue
        u, v, w, h = lab.box
        row = f"{lab.class_id} {u / width:.6f} {v / height:.6f} {w / width:.6f} {h / height:.6f}"
        det.append(row)
        if lab.visibility == 0:
            kx = ky = 0.0
        else:
            kx, ky = lab.uv[0] / width, lab.uv[1] / height
        pose.append(f"{row} {kx:.6f} {ky:.6f} {lab.visibility}")
    return det, pose


def render_dataset(scenario: Scenario, out: str | Path, cfg: DatasetConfig | None = None,
                   progress: Callable[[int, int], None] | None = None, prefix: str = "") -> dict:
    """Render ``cfg.frames`` labelled frames of ``scenario`` into ``out`` (see the module docstring).

    ``prefix`` starts every file name (``{prefix}00000.jpg``), so that several scenarios can
    share one data set; the summary and preview are then ``dataset-{prefix}.json`` and
    ``preview-{prefix}.png``, and ``data.yaml`` covers every part in the folder.

    Returns the summary also written to ``dataset.json``. A run that stops half-way keeps
    the frames already written (each frame is complete on disk before the next starts).
    """
    cfg = cfg or DatasetConfig()
    out = Path(out)
    for sub in ("images", "labels", "keypoints"):
        for split in ("train", "val"):
            (out / sub / split).mkdir(parents=True, exist_ok=True)
    (out / "meta").mkdir(parents=True, exist_ok=True)
    scene = EndoscopeScene(scenario, cfg.scene)
    cam = scenario.camera.pinhole()
    counts = {"train": 0, "val": 0}
    vis_counts = [0, 0, 0]
    boxes = 0
    previews: list[np.ndarray] = []
    with EndoscopeRenderer(scene, cam) as renderer:
        for k in range(cfg.frames):
            rng = np.random.default_rng([cfg.seed, k])
            split = "val" if rng.random() < cfg.val_fraction else "train"
            if cfg.randomize and k % cfg.randomize_every == 0:
                randomize_domain(scene, np.random.default_rng([cfg.seed, k // cfg.randomize_every, 1]))
                renderer.upload_texture()
            # geometry randomization draws from its own stream, so that without it the data set
            # is the one the same seed always gave
            shift, trocars = sample_geometry(scenario, cfg, scene.base_p_trocars, np.random.default_rng([cfg.seed, k, 2]))
            base_T_cam, tips, t = sample_view(scenario, cfg, rng, shift)
            scene.pose(base_T_cam, tips, t, jaw_openings=rng.uniform(0.0, math.radians(cfg.scene.jaw_open_deg),
                                                                       len(tips)), base_p_trocars=trocars)
            frame = renderer.render()
            labels = tip_labels(frame, scene, cam, base_T_cam, tips)
            d_typ = float(np.median([lab.depth for lab in labels]))
            optics = _random_optics(rng, max(d_typ, 0.02)) if cfg.randomize else OpticsConfig(specular=False)
            image = apply_optics(frame.bgr, frame.depth, optics, rng, camera=cam, tissue=frame.instrument < 0)
            name = f"{prefix}{k:05d}"
            cv2.imwrite(str(out / "images" / split / f"{name}.jpg"), image, [cv2.IMWRITE_JPEG_QUALITY, cfg.jpeg_quality])
            det, pose = yolo_rows(labels, cam.width, cam.height)
            (out / "labels" / split / f"{name}.txt").write_text("".join(r + "\n" for r in det))
            (out / "keypoints" / split / f"{name}.txt").write_text("".join(r + "\n" for r in pose))
            meta = {"frame": k, "split": split, "t_s": t, "base_T_cam": np.round(base_T_cam, 9).tolist(),
                    "optics": optics.model_dump(),
                    "tips": [{"name": lab.name, "class": lab.class_name, "uv_px": [round(c, 4) for c in lab.uv],
                              "depth_m": round(lab.depth, 6), "visibility": lab.visibility,
                              "box_px": None if lab.box is None else [round(float(c), 3) for c in lab.box],
                              "pixels": lab.pixels,
                              "centroid_px": None if lab.centroid is None else [round(c, 3) for c in lab.centroid]}
                             for lab in labels]}
            (out / "meta" / f"{name}.json").write_text(json.dumps(meta, indent=1))
            counts[split] += 1
            for lab in labels:
                vis_counts[lab.visibility] += 1
                boxes += lab.box is not None
            if len(previews) < cfg.preview_frames:
                previews.append(draw_labels(image, labels))
            if progress is not None:
                progress(k + 1, cfg.frames)
    names = "".join(f"  {i}: {n}\n" for i, n in enumerate(CLASS_NAMES))
    (out / "data.yaml").write_text(f"path: {out.resolve()}\ntrain: images/train\nval: images/val\nnames:\n{names}")
    (out / "data-pose.yaml").write_text(
        f"# pose labels live in keypoints/: copy or link them to labels/ to train a pose model\n"
        f"path: {out.resolve()}\ntrain: images/train\nval: images/val\nkpt_shape: [1, 3]\nnames:\n{names}")
    part = f"-{prefix.rstrip('_-')}" if prefix else ""
    if previews:
        cv2.imwrite(str(out / f"preview{part}.png"), mosaic(previews))
    summary = {"scenario": scenario.name, "config": cfg.model_dump(), "frames": counts,
               "tips": {"outside": vis_counts[0], "hidden": vis_counts[1], "visible": vis_counts[2]},
               "boxes": boxes, "classes": list(CLASS_NAMES)}
    (out / f"dataset{part}.json").write_text(json.dumps(summary, indent=1))
    return summary


def draw_labels(image: np.ndarray, labels: list[TipLabel]) -> np.ndarray:
    """Boxes (cyan) and keypoints: green visible, orange hidden."""
    img = image.copy()
    for lab in labels:
        if lab.box is not None:
            u, v, w, h = lab.box
            cv2.rectangle(img, (int(u - w / 2), int(v - h / 2)), (int(u + w / 2), int(v + h / 2)), (255, 255, 0), 1)
            cv2.putText(img, lab.class_name, (int(u - w / 2), max(10, int(v - h / 2) - 3)), cv2.FONT_HERSHEY_SIMPLEX,
                        0.4, (255, 255, 0), 1, cv2.LINE_AA)
        if lab.visibility > 0:
            colour = (0, 255, 0) if lab.visibility == 2 else (0, 140, 255)
            cv2.circle(img, (int(round(lab.uv[0])), int(round(lab.uv[1]))), 4, colour, 2)
    return img


def mosaic(images: list[np.ndarray], columns: int = 4, tile_width: int = 320) -> np.ndarray:
    """Tile images (scaled to ``tile_width``) into one picture, row by row."""
    h, w = images[0].shape[:2]
    th = int(round(h * tile_width / w))
    tiles = [cv2.resize(im, (tile_width, th), interpolation=cv2.INTER_AREA) for im in images]
    while len(tiles) % columns:
        tiles.append(np.zeros_like(tiles[0]))
    rows = [np.hstack(tiles[i:i + columns]) for i in range(0, len(tiles), columns)]
    return np.vstack(rows)
