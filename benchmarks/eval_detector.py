"""``make eval-detector``: the shipped detector's figures on the three held-out rendered sets.

Renders the held-out sets of the model card (once; they are kept under ``runs/``), then
scores a detector on each: mAP decoded as Ultralytics' validator does (``classwise``: every
class above the threshold a candidate, class-wise NMS; the figure to compare with published
mAPs), with one class per box (``single_label``: what the pipeline acts on) and with
class-agnostic NMS (``agnostic``: one box per tip, as the pipeline runs), and the Algorithm B tips
(``scopepilot dataset eval``). Prints a table and writes ``runs/eval_detector.json``.

- ``IV-C``: seed 001's two-instrument scenario. IV-D (in training) has the same two
  instruments, RCM and tissue plus a third instrument, so this set is held out in frames,
  lens poses and textures, not in geometry.
- ``HO-2`` (``benchmarks/scenarios/HO-2.yaml``): two crossing instruments under an RCM, a
  tissue plane and trajectories that no training scenario uses *in the base frame*. The
  renderer places the lens, the trocars and the tissue patch relative to the RCM, though,
  and relative to its RCM HO-2 is within 9 mm (tissue depth) and 6 mm (mean tip offset) of
  IV-D, which is in training: held out in trajectories, not in the geometry the camera sees.
- ``HO-3`` (``benchmarks/scenarios/HO-3.yaml``): two instruments off the trocar axis over
  tissue 222 mm under the RCM; relative to the RCM, its tissue depth and tip offsets are at
  least 30 mm from those of every training scene (``tests/test_scenario.py`` checks it).
  This is the set "from scenario settings not used in training".

Usage: ``python benchmarks/eval_detector.py [MODEL.onnx]`` (default: the shipped model).
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
RUNS = HERE.parent / "runs"
#: name → (scenario (built-in name or file), frames, seed, texture seed, folder)
HELD_OUT = {
    "IV-C": ("IV-C", 150, 777, 99, RUNS / "ds_heldout"),
    "HO-2": (str(HERE / "scenarios" / "HO-2.yaml"), 200, 777, 99, RUNS / "ds_ho2"),
    "HO-3": (str(HERE / "scenarios" / "HO-3.yaml"), 200, 777, 99, RUNS / "ds_ho3"),
}


def render_if_missing(scenario: str, frames: int, seed: int, texture_seed: int, out: Path) -> None:
    """What ``scopepilot dataset render --scenario[-file] S --frames N --seed s --texture-seed t
    --val-fraction 0.9 --out DIR`` writes, unless ``DIR/data.yaml`` is there already."""
    from scopepilot.render.dataset import DatasetConfig, render_dataset
    from scopepilot.render.scene import SceneConfig
    from scopepilot.sim.scenario import builtin_scenario, load_scenario

    if (out / "data.yaml").is_file():
        return
    sc = load_scenario(scenario) if scenario.endswith(".yaml") else builtin_scenario(scenario)
    cfg = DatasetConfig(frames=frames, seed=seed, val_fraction=0.9, scene=SceneConfig(texture_seed=texture_seed))
    print(f"rendering {sc.name}: {frames} frames into {out}")
    render_dataset(sc, out, cfg)


def main(model: str | None = None) -> dict:
    from scopepilot.render.evaluate import evaluate_tips
    from scopepilot.vision import SHIPPED_MODEL, OnnxDetector
    from scopepilot.vision.evaluation import evaluate_detector

    model_path = Path(model) if model else SHIPPED_MODEL
    results = {"model": str(model_path)}
    for name, (scenario, frames, seed, tex, out) in HELD_OUT.items():
        render_if_missing(scenario, frames, seed, tex, out)
        row = {}
        for nms, agnostic, multi in (("classwise", False, True), ("single_label", False, False), ("agnostic", True, False)):
            det = OnnxDetector(model_path, conf=0.001, iou=0.7, agnostic=agnostic, multi_label=multi)
            metrics = evaluate_detector(det, out / "data.yaml", "val")
            m = metrics.as_dict()
            row[nms] = {k: round(float(m[k]), 4) for k in ("precision", "recall", "mAP50", "mAP50-95")}
            row[nms]["mAP50_by_class"] = {det.class_names[c]: round(ap, 4) for c, ap in metrics.class_map50.items()}
        tips = evaluate_tips(out, model_path)
        row["tips"] = {k: (round(v, 3) if isinstance(v, float) else v) for k, v in tips.items()}
        results[name] = row
    print(f"{'set':6} {'mAP50 cw':>9} {'1-label':>9} {'mAP50 ag':>9} {'mAP50-95':>9} {'AlgB→centroid med px':>21} "
          f"{'matched':>9}   mAP50 by class (cw)")
    for name in HELD_OUT:
        r = results[name]
        t = r["tips"]
        by_class = ", ".join(f"{c} {ap:.3f}" for c, ap in r["classwise"]["mAP50_by_class"].items())
        print(f"{name:6} {r['classwise']['mAP50']:9.3f} {r['single_label']['mAP50']:9.3f} {r['agnostic']['mAP50']:9.3f} "
              f"{r['classwise']['mAP50-95']:9.3f} "
              f"{t['barycenter_error_median_px']:21.2f} {t['barycenter_matched']:>4}/{t['visible_tips']:<4}   {by_class}")
    RUNS.mkdir(exist_ok=True)
    (RUNS / "eval_detector.json").write_text(json.dumps(results, indent=2))
    print(f"written: {RUNS / 'eval_detector.json'}")
    return results


if __name__ == "__main__":
    main(sys.argv[1] if len(sys.argv) > 1 else None)
