"""What ``scopepilot detect-eval`` shows: its tables on the console and its JSON report.

:mod:`scopepilot.cli.detect_eval` scores; this module only prints and writes what it scored.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import TYPE_CHECKING, Sequence

from rich.console import Console
from rich.markup import escape
from rich.table import Table

from scopepilot.cli.errors import fail

if TYPE_CHECKING:
    from scopepilot.cli.detect_eval import OnnxRun
    from scopepilot.vision.algorithm_b import AlgorithmBConfig
    from scopepilot.vision.bootstrap import EvalIntervals, Interval
    from scopepilot.vision.pipeline import PerceptionConfig
    from scopepilot.vision.tip_metrics import TipMetrics
    from scopepilot.vision.tip_tracks import TipTracks

console = Console()


def print_detection(title: str, m: dict[str, float], per_class: dict[int, float], names: list[str]) -> None:
    """The per-class detection figures, as before the tip figures existed."""
    table = Table(title=escape(title))  # a title is markup
    for k in ("precision", "recall", "mAP50", "mAP50-95"):
        table.add_column(k, justify="right")
    table.add_row(*(f"{m[k]:.3f}" for k in ("precision", "recall", "mAP50", "mAP50-95")))
    console.print(table)
    if per_class:  # where the mean hides a weak class
        console.print(escape("mAP50 by class: " + ", ".join(
            f"{names[c] if c < len(names) else c} {ap:.3f}" for c, ap in sorted(per_class.items()))), soft_wrap=True)


def share_text(x: float) -> str:
    return "–" if math.isnan(x) else f"{x:.3f}"


def print_agnostic(m, excluded: Sequence[str]) -> None:
    note = f"; excluded: {', '.join(excluded)}" if excluded else ""
    console.print(escape(f"class-agnostic AP50 {m.map50:.3f} (AP50-95 {m.map50_95:.3f}, P {m.precision:.3f}, "
                         f"R {m.recall:.3f}; {m.n_labels} instrument boxes, every class one{note})"), soft_wrap=True)


def print_tips(t: "TipMetrics") -> None:
    """The pipeline figures, each over what it counts (the counts row)."""
    table = Table(title=escape(f"tips of `track --hold 0`: {t.frames} frames, {t.boxes} instrument boxes, {t.tips} tips"))
    for k in ("instrument recall", "tip precision", "false tips / frame", "instruments, no tip", "fused point nearer"):
        table.add_column(k, justify="right")
    table.add_row(share_text(t.instrument_recall), share_text(t.tip_precision), share_text(t.false_tips_per_frame),
                  share_text(t.frames_with_instruments_no_tip_share), share_text(t.fused_nearer_share))
    table.add_row(f"{t.boxes_with_tip}/{t.boxes}", f"{t.tips_in_box}/{t.tips}", f"{t.false_tips}/{t.frames}",
                  f"{t.frames_with_instruments_no_tip}/{t.frames_with_instruments}",
                  f"{t.frames_fused_nearer}/{t.frames_fused_compared}")
    console.print(table)
    console.print(escape(f"frames with instruments and no tip on any: {t.frames_with_instruments_no_tip_on_instrument}/"
                         f"{t.frames_with_instruments} ({share_text(t.frames_with_instruments_no_tip_on_instrument_share)})"),
                  soft_wrap=True)


#: how the console names each figure of :data:`scopepilot.vision.bootstrap.FIGURES`
FIGURE_LABELS = {"mAP50": "mAP50", "class_agnostic_AP50": "class-agnostic AP50", "instrument_recall": "instrument recall",
                 "tip_precision": "tip precision", "false_tips_per_frame": "false tips / frame",
                 "frames_with_instruments_no_tip_share": "instruments, no tip", "fused_nearer_share": "fused point nearer"}


def interval_text(x: "Interval", signed: bool = False) -> str:
    f = "{:+.3f}" if signed else "{:.3f}"
    return "–" if math.isnan(x.low) else f"{f.format(x.low)} … {f.format(x.high)}"


def print_intervals(s: "EvalIntervals") -> None:
    console.print(escape(
        f"{s.level:.0%} intervals (moving-block bootstrap, {s.resamples} resamples of {s.block_frames}-frame blocks; the spread "
        "within this split, not between videos): " + ", ".join(f"{FIGURE_LABELS[k]} {interval_text(v)}" for k, v in s.intervals.items())),
        soft_wrap=True)


def print_against(run: "OnnxRun", a: dict[str, float], other: "OnnxRun", b: dict[str, float],
                  gap: "EvalIntervals | None") -> None:
    """Both models' figures (``a`` of ``run``, ``b`` of ``other``) side by side, with the paired interval of their difference."""
    table = Table(title=escape(f"{run.model.name} against {other.model.name}, the same {len(run.frames)} frames"))
    for col in ("figure", run.model.name, other.model.name, "difference", "95 % interval" if gap is None else
                f"{gap.level:.0%} interval (paired)"):
        table.add_column(escape(col), justify="left" if col == "figure" else "right")
    for k, label in FIGURE_LABELS.items():
        table.add_row(label, share_text(a[k]), share_text(b[k]), "–" if math.isnan(a[k] - b[k]) else f"{a[k] - b[k]:+.3f}",
                      "not drawn (--intervals 0)" if gap is None else interval_text(gap[k], signed=True))
    console.print(table)


def against_report(a: dict[str, float], other: "OnnxRun", b: dict[str, float], gap: "EvalIntervals | None") -> dict:
    """The JSON's ``against``: the other model, the settings it ran with, its figures ``b`` and the differences ``a − b``."""
    algorithm_b = other.pipeline.algorithm_b
    return {"model": str(other.model), "nms_iou": other.detector.iou, "score": other.pipeline.detector.score,
            "algorithm_b": None if algorithm_b is None else algorithm_b.model_dump(mode="json"),
            "figures": {k: None if math.isnan(v) else v for k, v in b.items()},
            "difference": {k: None if math.isnan(a[k] - b[k]) else a[k] - b[k] for k in a},
            "difference_intervals": None if gap is None else gap.as_dict()}


def report(model: Path, data: Path, split: str, m: dict, per_class: dict, names: list, agnostic_m, excluded: Sequence[str],
           tips: "TipMetrics | None", track_conf: float, perception: "PerceptionConfig", tracks: "TipTracks",
           nms_iou: float | None, algorithm_b: "AlgorithmBConfig | None", score: str | None) -> dict:
    """Every figure of the run as JSON-ready data (a NaN share as ``null``)."""
    doc: dict = {
        "model": str(model), "data": str(data), "split": split, "nms_iou": nms_iou,
        "frames": tips.frames if tips is not None else None,
        "boxes": agnostic_m.n_labels if agnostic_m is not None else None,
        "detection": {**m, "mAP50_by_class": {str(names[c] if c < len(names) else c): ap for c, ap in sorted(per_class.items())}},
        "class_agnostic": None, "pipeline": None,
    }
    if agnostic_m is not None:
        doc["class_agnostic"] = {"AP50": agnostic_m.map50, "AP50-95": agnostic_m.map50_95, "precision": agnostic_m.precision,
                                 "recall": agnostic_m.recall, "boxes": agnostic_m.n_labels, "excluded_classes": list(excluded)}
    if tips is not None:
        doc["pipeline"] = {**tips.as_dict(), "settings": {
            "conf": track_conf, "iou": nms_iou, "score": score, "hold_s": tracks.config.hold_s, "merge_px": tracks.config.merge_px,
            "perception": perception.model_dump(mode="json"),
            # what ran on the boxes: the --config's setting, else the one the model file carries
            "algorithm_b": None if algorithm_b is None else algorithm_b.model_dump(mode="json")}}
    return doc


def write_json(path: Path, doc: dict) -> None:
    from scopepilot.outputs import atomic_write_text

    try:
        atomic_write_text(path, json.dumps(doc, indent=2, allow_nan=False) + "\n")  # whole or not at all
    except OSError as exc:
        fail(f"--json: {path} could not be written ({exc.strerror or exc})", code=1)
    console.print(escape(f"→ {path}"), soft_wrap=True)
