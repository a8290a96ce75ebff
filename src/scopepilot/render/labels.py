"""Ground-truth tip labels of a rendered frame: keypoint, visibility and tip box.

The tip is the centre of the instrument's jaws (see :mod:`scopepilot.render.scene`), and
the tip region is the jaws. Visibility follows the COCO/YOLO-pose convention:

- ``0`` — the tip is outside the image (or behind the lens);
- ``1`` — inside the image but hidden, by tissue or by another instrument (or its own shaft):
  at every pixel within ``radius_px`` of the projected tip the rendered surface lies more
  than ``depth_tol`` in front of the tip (depth map) and is not this instrument's own jaws
  (segmentation);
- ``2`` — visible: at some pixel of that neighbourhood the surface seen is the tip's own
  jaws (an open jaw seen edge-on covers the point between the jaws, yet the tip is in plain
  view), or lies behind the tip (as between open jaws).

``centroid`` is the centroid of the visible jaw pixels: what Algorithm B's barycenter
estimates when it segments the metal in the box. It differs from the keypoint (the
projected 3-D tip) when part of the jaws is hidden or out of the image.

The tip box is the bounding box of the instrument's visible jaw pixels (from the
segmentation), or ``None`` when fewer than ``min_pixels`` are visible; a data set keeps an
object only when it has a box.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from scopepilot.camera.pinhole import PinholeCamera
from scopepilot.render.renderer import RenderedFrame
from scopepilot.render.scene import CLASS_NAMES, EndoscopeScene

OUTSIDE, HIDDEN, VISIBLE = 0, 1, 2


@dataclass(frozen=True)
class TipLabel:
    """One instrument's tip in one frame (pixels, metres)."""

    index: int
    name: str
    class_id: int
    uv: tuple[float, float]  # projected true tip (px), NaN behind the lens
    depth: float  # optical-axis depth of the tip (m)
    visibility: int
    box: tuple[float, float, float, float] | None  # (u_centre, v_centre, w, h) px
    pixels: int  # visible tip-region pixels
    centroid: tuple[float, float] | None = None  # centroid of the visible jaw pixels (px)

    @property
    def class_name(self) -> str:
        return CLASS_NAMES[self.class_id]


def tip_labels(frame: RenderedFrame, scene: EndoscopeScene, camera: PinholeCamera, base_T_cam: np.ndarray,
               base_p_tips: np.ndarray, radius_px: int = 2, depth_tol: float = 0.003,
               min_pixels: int = 12) -> list[TipLabel]:
    """Labels of every instrument tip in ``frame`` (rendered from ``base_T_cam`` with tips ``(N, 3)``).

    Parameters
    ----------
    radius_px : int
        Neighbourhood (px) searched around the projected tip for its own pixels.
    depth_tol : float
        A surface closer than the tip by more than this (m) hides it.
    min_pixels : int
        Fewest visible tip-region pixels for a box.
    """
    cam_p = (np.asarray(base_p_tips, float) - base_T_cam[:3, 3]) @ base_T_cam[:3, :3]
    uv = camera.project(cam_p)
    H, W = frame.depth.shape
    out = []
    for ins in scene.instruments:
        i = ins.index
        z = float(cam_p[i, 2])
        u, v = (float(c) for c in uv[i])
        inside = z > 0 and -0.5 <= u < W - 0.5 and -0.5 <= v < H - 0.5
        vis = OUTSIDE
        if inside:
            c, r = int(round(u)), int(round(v))
            r0, r1 = max(0, r - radius_px), min(H, r + radius_px + 1)
            c0, c1 = max(0, c - radius_px), min(W, c + radius_px + 1)
            own_tip = (frame.instrument[r0:r1, c0:c1] == i) & frame.tip_region[r0:r1, c0:c1]
            unblocked = frame.depth[r0:r1, c0:c1] >= z - depth_tol
            vis = VISIBLE if bool(np.any(own_tip | unblocked)) else HIDDEN
        n, box, centroid = region_box_and_centroid((frame.instrument == i) & frame.tip_region)
        if n < min_pixels:
            box = centroid = None
        out.append(TipLabel(i, ins.name, ins.class_id, (u, v), z, vis, box, n, centroid))
    return out


def region_box_and_centroid(mask: np.ndarray) -> tuple[int, tuple | None, tuple | None]:
    """Pixel count, bounding box ``(u_centre, v_centre, w, h)`` and centroid ``(u, v)`` of a mask (px).

    The box spans pixel edges (pixel ``k`` covers ``[k − ½, k + ½]``); box and centroid are
    ``None`` for an empty mask.
    """
    rows, cols = np.nonzero(mask)
    if len(rows) == 0:
        return 0, None, None
    x0, x1 = cols.min() - 0.5, cols.max() + 0.5
    y0, y1 = rows.min() - 0.5, rows.max() + 0.5
    return len(rows), (0.5 * (x0 + x1), 0.5 * (y0 + y1), x1 - x0, y1 - y0), (float(cols.mean()), float(rows.mean()))
