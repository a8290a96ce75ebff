"""Tip localization scored against instrument boxes: the pipeline figures that matter to the robot.

Real laparoscopic frames are labelled with a box around each instrument's working end
(jaws, hook or clip head and a little shaft) but with no tip point, so the tips
``scopepilot track --hold 0`` produces are scored against those boxes. Every function here
is pure: it takes one frame's tips, fused tracking point and instrument boxes (px) and
counts; :func:`tip_metrics` sums the counts over a split.

Definitions (px, per frame unless summed)
-----------------------------------------
- A tip is **inside** a box ``(x1, y1, x2, y2)`` when ``x1 ≤ u ≤ x2`` and ``y1 ≤ v ≤ y2``:
  a tip exactly on an edge or a corner is inside.
- **Matching** (:func:`match_tips_to_boxes`): the (tip, box) pairs with the tip inside the
  box are taken nearest first, by the distance from the tip to the box's centre; a pair is
  kept when neither its tip nor its box is taken yet. Equal distances are taken in tip
  order, then box order. Greedy, not a maximum matching: a tip inside two boxes goes to the
  box whose centre it is nearest, even where that leaves the other box without a tip.
- **Instrument recall** = boxes matched to a tip / instrument boxes.
- **Tip precision** = tips inside some instrument box / tips. A tip inside a box already
  matched to another tip (two tips on one instrument) still counts as inside: it is on
  an instrument, but that instrument counts once in the recall.
- **False tips** are tips inside no instrument box; every tip of a frame with no
  instrument box is false. **False tips per frame** = false tips / frames (all frames).
- **Frames with instruments but no tip**: frames with at least one instrument box and no
  tip at all; their share is of the frames with instruments. **… no tip on an instrument**
  also counts frames whose tips are all false.
- **Fused point nearer**: in a frame with instruments and a fused tracking point, the
  instruments' centre ``c`` is the mean of the instrument boxes' centres; the frame counts
  when ``|f − c| < |o − c|`` for the fused point ``f`` and the image centre ``o`` — strictly,
  so a tie is not nearer. The share is of the frames with instruments and a fused point.

A share whose denominator is zero (no box, no tip, no such frame) is NaN.

Examples
--------
>>> import numpy as np
>>> boxes = np.array([[0.0, 0.0, 100.0, 100.0], [200.0, 0.0, 300.0, 100.0]])
>>> tips = np.array([[50.0, 50.0], [100.0, 20.0], [500.0, 50.0]])  # the second on an edge, the third outside
>>> match_tips_to_boxes(tips, boxes)
[(0, 0)]
>>> m = tip_metrics([FrameTips(tips, np.array([90.0, 50.0]), boxes, (320.0, 240.0))])
>>> m.instrument_recall, round(m.tip_precision, 3), m.false_tips_per_frame, m.fused_nearer_share
(0.5, 0.667, 1.0, 1.0)
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import Iterable

import numpy as np


@dataclass(frozen=True)
class FrameTips:
    """What the pipeline produced in one frame, and the frame's instrument boxes.

    Attributes
    ----------
    tips_uv : ndarray (K, 2)
        The tips (px): one per row ``scopepilot track`` writes for the frame.
    fused_uv : ndarray (2,) or None
        The fused tracking point (px), ``None`` when the frame has none.
    boxes_xyxy : ndarray (M, 4)
        The instrument boxes ``(x1, y1, x2, y2)`` (px), excluded classes already dropped.
    image_centre : (float, float)
        ``(u0, v0)`` (px), the principal point ``track`` commands towards: ``(w/2, h/2)``.
    """

    tips_uv: np.ndarray
    fused_uv: np.ndarray | None
    boxes_xyxy: np.ndarray
    image_centre: tuple[float, float]


def box_centres(boxes_xyxy: np.ndarray) -> np.ndarray:
    """Centres ``(M, 2)`` (px) of boxes ``(M, 4)`` given as ``(x1, y1, x2, y2)``."""
    boxes = np.asarray(boxes_xyxy, dtype=float).reshape(-1, 4)
    return (boxes[:, :2] + boxes[:, 2:]) / 2


def tips_inside(tips_uv: np.ndarray, boxes_xyxy: np.ndarray) -> np.ndarray:
    """``(K, M)`` flags: tip ``k`` lies inside box ``m``, edges included (closed boxes)."""
    tips = np.asarray(tips_uv, dtype=float).reshape(-1, 2)
    boxes = np.asarray(boxes_xyxy, dtype=float).reshape(-1, 4)
    u, v = tips[:, 0:1], tips[:, 1:2]
    return (boxes[:, 0] <= u) & (u <= boxes[:, 2]) & (boxes[:, 1] <= v) & (v <= boxes[:, 3])


def match_tips_to_boxes(tips_uv: np.ndarray, boxes_xyxy: np.ndarray) -> list[tuple[int, int]]:
    """Greedy one-to-one matching of tips to the boxes they lie in, nearest box centre first.

    Parameters
    ----------
    tips_uv : ndarray (K, 2)
        Tips (px).
    boxes_xyxy : ndarray (M, 4)
        Boxes (px).

    Returns
    -------
    list of (int, int)
        ``(tip index, box index)`` in the order taken; each tip and each box at most once.
    """
    tips = np.asarray(tips_uv, dtype=float).reshape(-1, 2)
    inside = tips_inside(tips, boxes_xyxy)
    k, m = np.nonzero(inside)  # row-major: tip order, then box order
    dist = np.linalg.norm(tips[k] - box_centres(boxes_xyxy)[m], axis=1)
    pairs: list[tuple[int, int]] = []
    used_tips: set[int] = set()
    used_boxes: set[int] = set()
    for i in np.argsort(dist, kind="stable"):  # stable: equal distances keep tip, then box order
        tip, box = int(k[i]), int(m[i])
        if tip not in used_tips and box not in used_boxes:
            used_tips.add(tip)
            used_boxes.add(box)
            pairs.append((tip, box))
    return pairs


def fused_point_nearer(fused_uv: np.ndarray, image_centre: tuple[float, float], boxes_xyxy: np.ndarray) -> bool:
    """Whether the fused point is strictly nearer the instruments' centre than the image centre is.

    The instruments' centre is the mean of the boxes' centres (px); a tie is not nearer.
    The steering question: following the fused point moves the view towards the
    instruments only when it beats leaving the camera where it is.

    Raises
    ------
    ValueError
        With no box: there is no instruments' centre to compare with.
    """
    centres = box_centres(boxes_xyxy)
    if len(centres) == 0:
        raise ValueError("tip metrics: no instrument box, so no instruments' centre to compare the fused point with")
    c = centres.mean(axis=0)
    return bool(np.linalg.norm(np.asarray(fused_uv, dtype=float) - c) < np.linalg.norm(np.asarray(image_centre) - c))


@dataclass(frozen=True)
class FrameCounts:
    """The counts of one frame that :func:`tip_metrics` sums."""

    boxes: int
    tips: int
    boxes_with_tip: int  # boxes matched to a tip (recall's numerator)
    tips_in_box: int  # tips inside some box (precision's numerator)
    fused_compared: bool  # instruments and a fused point: the frame enters the comparison
    fused_nearer: bool


def count_frame(frame: FrameTips) -> FrameCounts:
    """Count one frame (see the module docstring for each definition)."""
    inside = tips_inside(frame.tips_uv, frame.boxes_xyxy)
    n_boxes, n_tips = inside.shape[1], inside.shape[0]
    compared = n_boxes > 0 and frame.fused_uv is not None
    return FrameCounts(
        boxes=n_boxes,
        tips=n_tips,
        boxes_with_tip=len(match_tips_to_boxes(frame.tips_uv, frame.boxes_xyxy)),
        tips_in_box=int(inside.any(axis=1).sum()),
        fused_compared=compared,
        fused_nearer=compared and fused_point_nearer(frame.fused_uv, frame.image_centre, frame.boxes_xyxy),
    )


def _share(numerator: int, denominator: int) -> float:
    """``numerator / denominator``, NaN when nothing was counted (not 0: nothing failed either)."""
    return numerator / denominator if denominator else math.nan


@dataclass(frozen=True)
class TipMetrics:
    """The pipeline figures of a split: counts, and the shares as properties."""

    frames: int = 0
    boxes: int = 0
    tips: int = 0
    boxes_with_tip: int = 0
    tips_in_box: int = 0
    frames_with_instruments: int = 0
    frames_with_instruments_no_tip: int = 0
    frames_with_instruments_no_tip_on_instrument: int = 0
    frames_fused_compared: int = 0
    frames_fused_nearer: int = 0

    @property
    def false_tips(self) -> int:
        """Tips inside no instrument box."""
        return self.tips - self.tips_in_box

    @property
    def instrument_recall(self) -> float:
        return _share(self.boxes_with_tip, self.boxes)

    @property
    def tip_precision(self) -> float:
        return _share(self.tips_in_box, self.tips)

    @property
    def false_tips_per_frame(self) -> float:
        return _share(self.false_tips, self.frames)

    @property
    def frames_with_instruments_no_tip_share(self) -> float:
        return _share(self.frames_with_instruments_no_tip, self.frames_with_instruments)

    @property
    def frames_with_instruments_no_tip_on_instrument_share(self) -> float:
        return _share(self.frames_with_instruments_no_tip_on_instrument, self.frames_with_instruments)

    @property
    def fused_nearer_share(self) -> float:
        return _share(self.frames_fused_nearer, self.frames_fused_compared)

    def as_dict(self) -> dict[str, float | int | None]:
        """Counts and shares, a NaN share as ``None`` (JSON ``null``)."""
        shares = {name: getattr(self, name) for name in (
            "instrument_recall", "tip_precision", "false_tips_per_frame", "frames_with_instruments_no_tip_share",
            "frames_with_instruments_no_tip_on_instrument_share", "fused_nearer_share")}
        out: dict[str, float | int | None] = {**asdict(self), "false_tips": self.false_tips}
        out.update({k: None if math.isnan(v) else v for k, v in shares.items()})
        return out


def add_frame(total: TipMetrics, c: FrameCounts) -> TipMetrics:
    """``total`` with one more frame's counts."""
    has_instruments = c.boxes > 0
    return TipMetrics(
        frames=total.frames + 1,
        boxes=total.boxes + c.boxes,
        tips=total.tips + c.tips,
        boxes_with_tip=total.boxes_with_tip + c.boxes_with_tip,
        tips_in_box=total.tips_in_box + c.tips_in_box,
        frames_with_instruments=total.frames_with_instruments + has_instruments,
        frames_with_instruments_no_tip=total.frames_with_instruments_no_tip + (has_instruments and c.tips == 0),
        frames_with_instruments_no_tip_on_instrument=(total.frames_with_instruments_no_tip_on_instrument
                                                      + (has_instruments and c.tips_in_box == 0)),
        frames_fused_compared=total.frames_fused_compared + c.fused_compared,
        frames_fused_nearer=total.frames_fused_nearer + c.fused_nearer,
    )


def summed(counts: Iterable[FrameCounts]) -> TipMetrics:
    """The pipeline figures of frames already counted (:func:`count_frame`)."""
    total = TipMetrics()
    for c in counts:
        total = add_frame(total, c)
    return total


def tip_metrics(frames: Iterable[FrameTips]) -> TipMetrics:
    """The pipeline figures over ``frames`` (see the module docstring)."""
    return summed(count_frame(frame) for frame in frames)
