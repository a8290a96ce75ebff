"""How far a figure of ``detect-eval`` could move on another stretch of the same video.

A detector scored on one video of a few hundred frames gives figures with a real sampling
error: on m2cai16's v07 (183 boxes) one box more or less moves the instrument recall by
0.005. This module puts an interval around each figure by resampling the frames.

Frames of one video are not independent: at m2cai16's 1 frame/s the same instruments sit
in the same place for tens of seconds, so resampling single frames would treat 30
near-copies as 30 pieces of evidence and give intervals far too narrow. The **moving-block
bootstrap** (Künsch, *Ann. Statist.* 17, 1989) resamples runs of ``block`` consecutive
frames instead: each resample is ``ceil(n / block)`` blocks whose first frames are drawn
uniformly from ``0 … n − block``, cut to ``n`` frames. The interval is the percentile
interval of the figure over the resamples. A resample where a figure is undefined (no box
for the recall or for mAP50, no tip for the precision) is left out of that figure's
interval. mAP50 is the mean over the classes that have a box in the resample, as it is on
any split, so a rare class (m2cai16's Hook) enters some resamples and not others.

What it does not measure: the difference between videos. v07 and v08 differ by 0.1–0.2 in
recall for the same weights, far more than either interval is wide; a figure on one video
says little about the next one, and no resampling of that video can tell how little.

Examples
--------
>>> import numpy as np
>>> hits = np.r_[np.ones(80), np.zeros(20)]  # 80 of 100 frames hold a tip, the misses in one run
>>> iv = block_interval(lambda idx: hits[idx].mean(), len(hits), resamples=500, block=10, seed=1)
>>> iv.low < 0.8 < iv.high, iv.high - iv.low > 0.1
(True, True)
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from typing import Callable, Sequence

import numpy as np

from scopepilot.vision.evaluation import FrameMatches, metrics_of_frames
from scopepilot.vision.tip_metrics import FrameCounts, TipMetrics, add_frame

#: defaults of ``detect-eval``: 1000 resamples of 10-frame blocks (10 s at m2cai16's 1 frame/s), 95 %
RESAMPLES = 1000
BLOCK_FRAMES = 10
LEVEL = 0.95
SEED = 0


@dataclass(frozen=True)
class Interval:
    """A percentile bootstrap interval ``[low, high]`` at ``level`` (NaN where no resample had the figure)."""

    low: float
    high: float
    level: float

    def as_list(self) -> list[float | None]:
        return [None if math.isnan(x) else x for x in (self.low, self.high)]


def block_indices(n: int, block: int, rng: np.random.Generator) -> np.ndarray:
    """Frame indices of one moving-block resample of ``n`` frames in runs of ``block``.

    A ``block`` of ``n`` or more frames is one block: every resample is then the split itself.
    """
    if n <= 0:
        return np.zeros(0, int)
    block = min(block, n)
    starts = rng.integers(0, n - block + 1, size=math.ceil(n / block))
    return (starts[:, None] + np.arange(block)[None, :]).reshape(-1)[:n]


def resample_indices(n: int, resamples: int = RESAMPLES, block: int = BLOCK_FRAMES, seed: int = SEED) -> list[np.ndarray]:
    """``resamples`` moving-block resamples of ``n`` frames; the same seed gives the same ones."""
    if resamples < 1 or block < 1:
        raise ValueError(f"bootstrap: need resamples ≥ 1 and block ≥ 1, got {resamples} and {block}")
    rng = np.random.default_rng(seed)
    return [block_indices(n, block, rng) for _ in range(resamples)]


def _check_level(level: float) -> None:
    if not 0 < level < 1:
        raise ValueError(f"bootstrap: the level must lie between 0 and 1, got {level}")


def percentile_interval(values: Sequence[float], level: float = LEVEL) -> Interval:
    """The central ``level`` share of ``values``, NaNs left out."""
    _check_level(level)
    v = np.asarray(values, float)
    v = v[np.isfinite(v)]
    if not len(v):
        return Interval(math.nan, math.nan, level)
    tail = (1 - level) / 2 * 100
    low, high = np.percentile(v, [tail, 100 - tail])
    return Interval(float(low), float(high), level)


def block_interval(statistic: Callable[[np.ndarray], float], n: int, resamples: int = RESAMPLES,
                   block: int = BLOCK_FRAMES, level: float = LEVEL, seed: int = SEED) -> Interval:
    """The ``level`` percentile interval of ``statistic(indices)`` over moving-block resamples.

    Parameters
    ----------
    statistic
        The figure of the frames at the given indices (a resample repeats some, drops others).
    n
        Number of frames, in time order.
    resamples, block, level, seed
        Resamples drawn, frames per block, coverage (0–1), and the generator's seed: the same
        seed gives the same interval.
    """
    _check_level(level)  # before the work, not after it
    return percentile_interval([statistic(idx) for idx in resample_indices(n, resamples, block, seed)], level)


#: the figures that get an interval: mAP50, class-agnostic AP50, then the tip figures as
#: :class:`TipMetrics` names them
TIP_FIGURES = ("instrument_recall", "tip_precision", "false_tips_per_frame", "frames_with_instruments_no_tip_share",
               "fused_nearer_share")
FIGURES = ("mAP50", "class_agnostic_AP50", *TIP_FIGURES)


@dataclass(frozen=True)
class EvalFrames:
    """One model's per-frame results on a split, the three lists over the same frames in file order."""

    #: detections matched class by class (mAP50)
    matches: Sequence[FrameMatches]
    #: detections matched with every instrument class one (class-agnostic AP50)
    agnostic: Sequence[FrameMatches]
    #: the tip pipeline's counts (the tip figures)
    counts: Sequence[FrameCounts]

    def __post_init__(self) -> None:
        if not len(self.matches) == len(self.agnostic) == len(self.counts):
            raise ValueError(f"bootstrap: {len(self.matches)}, {len(self.agnostic)} and {len(self.counts)} frames; "
                             "the figures need the same frames")

    def __len__(self) -> int:
        return len(self.counts)


class _Figures:
    """Every figure of any resample of one :class:`EvalFrames`, the work done once up front."""

    def __init__(self, frames: EvalFrames) -> None:
        # IoU 0.5 alone is all mAP50 needs: a tenth of the AP work per resample
        self.at50, self.agnostic50 = ([FrameMatches(f.tp[:, :1], f.conf, f.pred_cls, f.gt_cls) for f in matches]
                                      for matches in (frames.matches, frames.agnostic))
        # TipMetrics is a sum over frames: a resample's counts are the sum of each frame's
        # contribution (add_frame to an empty total) over the resample's indices
        self.names = [f.name for f in fields(TipMetrics)]
        self.table = np.array([[getattr(add_frame(TipMetrics(), c), k) for k in self.names] for c in frames.counts],
                              int).reshape(-1, len(self.names))

    def __call__(self, idx: np.ndarray) -> np.ndarray:
        tips = TipMetrics(**dict(zip(self.names, map(int, self.table[idx].sum(axis=0)))))
        return np.array([_ap50([self.at50[i] for i in idx]), _ap50([self.agnostic50[i] for i in idx]),
                         *(getattr(tips, name) for name in TIP_FIGURES)], float)


def _ap50(frames: Sequence[FrameMatches]) -> float:
    """mAP50 of ``frames``, NaN without a ground-truth box (where the metrics give 0: nothing to find is no miss)."""
    if not any(len(f.gt_cls) for f in frames):
        return math.nan
    return metrics_of_frames(frames).map50


@dataclass(frozen=True)
class EvalIntervals:
    """An interval for each of :data:`FIGURES`, with how they were drawn.

    For :func:`difference_intervals` each interval is of a difference (this model − the other).
    """

    intervals: dict[str, Interval]
    resamples: int
    block_frames: int

    def __getitem__(self, figure: str) -> Interval:
        return self.intervals[figure]

    @property
    def level(self) -> float:
        """The coverage every interval was drawn at."""
        return next(iter(self.intervals.values())).level

    def as_dict(self) -> dict:
        """JSON-ready: each interval as ``[low, high]`` (``null`` where no resample had the figure)."""
        return {"level": self.level, "method": "moving-block bootstrap over the frames in file order, percentile interval",
                "resamples": self.resamples, "block_frames": self.block_frames, "seed": SEED,
                **{k: v.as_list() for k, v in self.intervals.items()}}


def figures(frames: EvalFrames) -> dict[str, float]:
    """Each of :data:`FIGURES` over all of ``frames`` (the point the intervals are around)."""
    return dict(zip(FIGURES, map(float, _Figures(frames)(np.arange(len(frames))))))


def _intervals(values: np.ndarray, resamples: int, block: int, level: float) -> EvalIntervals:
    return EvalIntervals({name: percentile_interval(values[:, j], level) for j, name in enumerate(FIGURES)}, resamples, block)


def _values(figures: _Figures, resamples: list[np.ndarray]) -> np.ndarray:
    return np.array([figures(idx) for idx in resamples], float).reshape(-1, len(FIGURES))


def eval_intervals(frames: EvalFrames, resamples: int = RESAMPLES, block: int = BLOCK_FRAMES, level: float = LEVEL,
                   seed: int = SEED) -> EvalIntervals:
    """The interval of each figure of ``frames``, every figure over the same resamples."""
    _check_level(level)  # before the work, not after it
    values = _values(_Figures(frames), resample_indices(len(frames), resamples, block, seed))
    return _intervals(values, resamples, block, level)


def paired_intervals(frames: EvalFrames, other: EvalFrames, resamples: int = RESAMPLES, block: int = BLOCK_FRAMES,
                     level: float = LEVEL, seed: int = SEED) -> tuple[EvalIntervals, EvalIntervals]:
    """``frames``' own intervals, and those of each figure's difference ``frames`` − ``other``.

    Two models scored on the same frames. Paired: each resample draws the same frames for
    both, so what the two share (a hard stretch of video that both miss) cancels, and the
    interval of the difference is then narrower than either model's own, usually by far.
    An interval that excludes 0 is a difference that another stretch of this video would,
    at ``level``, not reverse.
    """
    if len(frames) != len(other):
        raise ValueError(f"bootstrap: the two models were scored on {len(frames)} and {len(other)} frames; "
                         "a paired difference needs the same frames")
    _check_level(level)
    drawn = resample_indices(len(frames), resamples, block, seed)
    mine = _values(_Figures(frames), drawn)
    return _intervals(mine, resamples, block, level), _intervals(mine - _values(_Figures(other), drawn), resamples, block, level)


def difference_intervals(frames: EvalFrames, other: EvalFrames, resamples: int = RESAMPLES, block: int = BLOCK_FRAMES,
                         level: float = LEVEL, seed: int = SEED) -> EvalIntervals:
    """The intervals of each figure's difference ``frames`` − ``other`` (:func:`paired_intervals`)."""
    return paired_intervals(frames, other, resamples, block, level, seed)[1]
