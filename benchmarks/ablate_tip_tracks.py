"""The tip tracks' effect on the closed loop through vision (docs/rendering.md, "Tips between frames").

Runs one scenario (IV-D by default, 10 s, the shipped detector) through the rendered view
four times: the seed's per-frame tips (hold 0, no merge), merge only, hold only, and both
(the default), and prints the tracking figures of each next to the geometric-truth run.

Usage: ``python benchmarks/ablate_tip_tracks.py [SCENARIO] [MODEL.onnx]``
"""

from __future__ import annotations

import sys

VARIANTS = {"seed (hold 0, no merge)": (0.0, 0.0), "merge only": (0.0, 15.0),
            "hold 0.3 s only": (0.3, 0.0), "hold 0.3 s + merge (default)": (0.3, 15.0)}
FIGURES = ("pixel_error_mean_px", "camera_path_m", "image_shake", "detection_recall", "tips_held_fraction")


def main(scenario: str = "IV-D", model: str | None = None) -> dict:
    from scopepilot.sim.loop import ClosedLoopSimulator
    from scopepilot.sim.scenario import builtin_scenario
    from scopepilot.sim.vision_loop import VisionLoopConfig, VisionLoopSimulator, make_perception
    from scopepilot.vision.tip_tracks import TipTrackConfig

    sc = builtin_scenario(scenario)
    rows = {"geometric truth": ClosedLoopSimulator(sc).run().metrics}
    for name, (hold, merge) in VARIANTS.items():
        cfg = VisionLoopConfig(tracks=TipTrackConfig(hold_s=hold, merge_px=merge))
        rows[name] = VisionLoopSimulator(sc, make_perception("detector", model), config=cfg).run().metrics
    print(f"{scenario}: {'':30s} " + " ".join(f"{f:>20s}" for f in FIGURES))
    for name, m in rows.items():
        print(f"{'':{len(scenario) + 2}s}{name:30s} " + " ".join(f"{m.get(f, float('nan')):20.4f}" for f in FIGURES))
    return rows


if __name__ == "__main__":
    main(*(sys.argv[1:3]))
