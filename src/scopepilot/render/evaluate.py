"""Tip localization on a rendered data set: Algorithm B barycenters against the rendered truth.

For every frame of a split, the perception pipeline (detector → Algorithm B) runs on the
image, and each *visible* true tip (``meta/*.json``, visibility 2, with a box) is matched to
the nearest barycenter within ``match_px``. Two truths are scored:

- ``barycenter_error_*``: against the centroid of the tip's rendered jaw pixels (from the
  segmentation): the quantity Algorithm B's barycenter estimates (DESIGN §4, Eq. 12–13),
  so this is the localization error of detector + Algorithm B;
- ``tip_error_*``: against the keypoint, the projected 3-D tip (the centre of the jaws).
  The centroid of a region seen in perspective is not the image of its 3-D centre (the
  near end looks larger), so this error keeps an offset of about 12 px even with true
  boxes and a perfect segmentation (the median of ``|keypoint − centroid|`` on IV-C).

Each comes with its median, 90th percentile and recall (share of visible tips matched).
"""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np

from scopepilot.vision.algorithm_b import AlgorithmBConfig
from scopepilot.vision.tip_tracks import greedy_match


def evaluate_tips(dataset: str | Path, model_path: str | Path | None = None, split: str = "val",
                  match_px: float = 25.0, max_frames: int | None = None,
                  algorithm_b: AlgorithmBConfig | None = None) -> dict:
    """Score the pipeline's tips on ``dataset`` (a folder written by ``scopepilot dataset render``).

    ``algorithm_b`` defaults to :meth:`AlgorithmBConfig.rendered`.

    Raises
    ------
    FileNotFoundError
        When the folder has no ``meta/`` (it is not a rendered data set) or the split is empty.
    """
    from scopepilot.vision import PerceptionConfig, TipPipeline, load_detector

    root = Path(dataset)
    metas = sorted((root / "meta").glob("*.json"))
    if not metas:
        raise FileNotFoundError(f"{root}: no meta/*.json; give a folder written by `scopepilot dataset render`")
    pipe = TipPipeline(load_detector(model_path),
                       PerceptionConfig(algorithm_b=algorithm_b or AlgorithmBConfig.rendered()))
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
        errors += [e for _, _, e in greedy_match(true, found, match_px)]
        cen = np.array([t["centroid_px"] for t in meta["tips"] if t["visibility"] == 2 and t.get("centroid_px")],
                       float).reshape(-1, 2)
        centroid_errors += [e for _, _, e in greedy_match(cen, found, match_px)]
        frames += 1
    if frames == 0:
        raise FileNotFoundError(f"{root}: split {split!r} has no frames")
    def stats(name: str, errs: list[float]) -> dict:
        e = np.asarray(errs)
        return {f"{name}_matched": len(e), f"{name}_recall": len(e) / visible if visible else float("nan"),
                f"{name}_error_median_px": float(np.median(e)) if len(e) else float("nan"),
                f"{name}_error_p90_px": float(np.percentile(e, 90)) if len(e) else float("nan")}

    return {"frames": frames, "visible_tips": visible, **stats("barycenter", centroid_errors), **stats("tip", errors)}
