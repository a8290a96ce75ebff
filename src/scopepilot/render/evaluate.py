"""Tip localization on a rendered data set: Algorithm B barycenters against the rendered true tips.

For every frame of a split, the perception pipeline (detector → Algorithm B) runs on the
image; each *visible* true tip (``meta/*.json``, visibility 2, with a box) is matched to
the nearest barycenter within ``match_px``. Reports the median and 90th-percentile
distance (px) and the share of visible tips found (recall); the same against the
centroid of the visible tip region (what a barycenter estimates, ``centroid_error_*``).
"""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np

from scopepilot.sim.vision_loop import match_tips


def evaluate_tips(dataset: str | Path, model_path: str | Path | None = None, split: str = "val",
                  match_px: float = 25.0, max_frames: int | None = None) -> dict:
    """Score the pipeline's tips on ``dataset`` (a folder written by ``scopepilot dataset render``).

    Raises
    ------
    FileNotFoundError
        When the folder has no ``meta/`` (it is not a rendered data set) or the split is empty.
    """
    from scopepilot.vision import TipPipeline, load_detector

    root = Path(dataset)
    metas = sorted((root / "meta").glob("*.json"))
    if not metas:
        raise FileNotFoundError(f"{root}: no meta/*.json; give a folder written by `scopepilot dataset render`")
    pipe = TipPipeline(load_detector(model_path))
    errors: list[float] = []
    centroid_errors: list[float] = []
    visible = 0
    frames = 0
    for path in metas:
        meta = json.loads(path.read_text())
        if meta["split"] != split:
            continue
        if max_frames is not None and frames >= max_frames:
            break
        image = cv2.imread(str(root / "images" / split / f"{path.stem}.jpg"))
        res = pipe.process(image)
        found = np.array([[t.u, t.v] for t in res.tips], float).reshape(-1, 2)
        true = np.array([t["uv_px"] for t in meta["tips"] if t["visibility"] == 2 and t["box_px"]], float)
        true = true.reshape(-1, 2)
        visible += len(true)
        errors += [e for _, _, e in match_tips(true, found, match_px)]
        cen = np.array([t["centroid_px"] for t in meta["tips"] if t["visibility"] == 2 and t.get("centroid_px")],
                       float).reshape(-1, 2)
        centroid_errors += [e for _, _, e in match_tips(cen, found, match_px)]
        frames += 1
    if frames == 0:
        raise FileNotFoundError(f"{root}: split {split!r} has no frames")
    e = np.asarray(errors)
    return {"frames": frames, "visible_tips": visible, "matched": len(errors),
            "recall": len(errors) / visible if visible else float("nan"),
            "tip_error_median_px": float(np.median(e)) if len(e) else float("nan"),
            "tip_error_p90_px": float(np.percentile(e, 90)) if len(e) else float("nan"),
            "centroid_matched": len(centroid_errors),
            "centroid_error_median_px": float(np.median(centroid_errors)) if centroid_errors else float("nan")}
