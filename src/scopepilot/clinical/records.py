"""Tip positions of one video (or label sequence): the unit that sources produce and the cache stores.

Every source builds its records through :meth:`TipRecords.from_frames`, which applies the one
rule on impossible tips: a tip is a point *in* the image, so a tip outside
``[0, W] × [0, H]`` px is a labelling (or image size) error. Such a tip is not counted, and
neither is the rest of its frame: the frame's instrument count — the split of Table I — is
then unknown, and counting the remaining tips as a frame with fewer instruments would bias
that case. Both are counted in the notes (``tips_outside_image``,
``frames_excluded_for_invalid_tip``). A NaN/inf position in a label file is rejected by its
source before this (a corrupt file, named with its line); one from a detector is left out
here the same way and counted as ``tips_not_finite``. This keeps every distance within the
half diagonal, so Appendix G's advice stays inside the image.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from scopepilot.outputs import atomic_path

MAX_IMAGE_PX = 65535
"""Largest image side accepted, px: no video or JPEG frame is larger (their size fields are 16-bit)."""
INVALID_TIP_NOTES = ("tips_not_finite", "tips_outside_image", "frames_excluded_for_invalid_tip")
"""The counters of :func:`valid_frames`, always present (zeros too) so that a report shows them."""


@dataclass
class TipRecords:
    """All tips of the counted frames of one video.

    Attributes
    ----------
    name : str
        The video's name (unique within a run; the cache key is derived from it).
    width, height : int
        Image size, px.
    u, v : ndarray of float, shape (N,)
        Tip positions, px, from the top-left corner.
    class_index : ndarray of int, shape (N,)
        Index into ``class_names``.
    n_in_frame : ndarray of int, shape (N,)
        Number of instruments (tips) in the tip's frame: the split of Table I.
    frame : ndarray of int, shape (N,)
        Frame number of each tip.
    class_names : list of str
        Instrument class names, in the order the source defines.
    frames_by_count : dict of int to int
        Number of counted frames with exactly k tips (k = 0 included).
    notes : dict of str to int
        Counters the run reports (e.g. ``annotations_without_id``, ``tips_outside_image``).
    partial : str
        Why the result covers only part of the source ('' when complete), e.g. a video
        whose container declares more frames than could be decoded (truncated). Stored in
        the cache with the result, so a run from the cache flags it too.
    """

    name: str
    width: int
    height: int
    u: np.ndarray
    v: np.ndarray
    class_index: np.ndarray
    n_in_frame: np.ndarray
    frame: np.ndarray
    class_names: list[str]
    frames_by_count: dict[int, int] = field(default_factory=dict)
    notes: dict[str, int] = field(default_factory=dict)
    partial: str = ""

    @classmethod
    def from_frames(cls, name: str, width: int, height: int, class_names: list[str],
                    frames: list[tuple[int, list[tuple[float, float, int]]]],
                    notes: dict[str, int] | None = None, partial: str = "") -> "TipRecords":
        """Build from ``[(frame_number, [(u, v, class_index), ...]), ...]`` of counted frames.

        Frames with an impossible tip are left out and counted (:func:`valid_frames`).
        """
        frames, invalid = valid_frames(frames, width, height)
        notes = {**(notes or {}), **invalid}
        u, v, c, n, f = [], [], [], [], []
        by_count: dict[int, int] = {}
        for frame_no, tips in frames:
            by_count[len(tips)] = by_count.get(len(tips), 0) + 1
            for tu, tv, tc in tips:
                u.append(tu), v.append(tv), c.append(tc), n.append(len(tips)), f.append(frame_no)
        return cls(name=name, width=width, height=height,
                   u=np.asarray(u, float), v=np.asarray(v, float),
                   class_index=np.asarray(c, np.int64), n_in_frame=np.asarray(n, np.int64),
                   frame=np.asarray(f, np.int64), class_names=list(class_names),
                   frames_by_count=by_count, notes=notes, partial=partial)

    @property
    def n_frames(self) -> int:
        """Number of counted frames."""
        return sum(self.frames_by_count.values())

    def distances_px(self) -> np.ndarray:
        """Distance of each tip from the image centre ``(width/2, height/2)``, px."""
        return np.hypot(self.u - self.width / 2.0, self.v - self.height / 2.0)

    def class_labels(self) -> np.ndarray:
        """Class name of each tip."""
        names = np.asarray(self.class_names + [""], dtype=object)
        return names[self.class_index] if len(self.class_index) else np.asarray([], dtype=object)

    # --- cache -----------------------------------------------------------------------------
    def save(self, path: Path, fingerprint: str) -> None:
        """Write to ``path`` (.npz) atomically, so an interrupted run never leaves half a file."""
        meta = dict(name=self.name, width=self.width, height=self.height,
                    class_names=self.class_names, fingerprint=fingerprint,
                    frames_by_count={str(k): v for k, v in self.frames_by_count.items()},
                    notes=self.notes, partial=self.partial)
        with atomic_path(path) as tmp, open(tmp, "wb") as fh:  # a file object: np.savez adds no suffix
            np.savez(fh, u=self.u, v=self.v, class_index=self.class_index,
                     n_in_frame=self.n_in_frame, frame=self.frame, meta=np.asarray(json.dumps(meta)))

    @classmethod
    def load(cls, path: Path) -> tuple["TipRecords", str]:
        """Read a cached file; returns the records and the fingerprint they were made with."""
        with np.load(path, allow_pickle=False) as z:
            meta = json.loads(str(z["meta"]))
            rec = cls(name=meta["name"], width=int(meta["width"]), height=int(meta["height"]),
                      u=z["u"], v=z["v"], class_index=z["class_index"], n_in_frame=z["n_in_frame"],
                      frame=z["frame"], class_names=list(meta["class_names"]),
                      frames_by_count={int(k): int(v) for k, v in meta["frames_by_count"].items()},
                      notes={k: int(v) for k, v in meta["notes"].items()},
                      partial=str(meta["partial"]))
        return rec, meta["fingerprint"]


def _tip_problem(u: float, v: float, width: int, height: int) -> str | None:
    """The note a tip at ``(u, v)`` px is counted under, or None for a tip inside the image."""
    if not (math.isfinite(u) and math.isfinite(v)):
        return "tips_not_finite"
    if not (0.0 <= u <= width and 0.0 <= v <= height):
        return "tips_outside_image"
    return None


def valid_frames(frames: list[tuple[int, list[tuple[float, float, int]]]], width: int,
                 height: int) -> tuple[list, dict[str, int]]:
    """The frames whose every tip lies in the ``width × height`` px image, and the counts of the rest.

    Returns
    -------
    kept : list
        The frames without an impossible tip, unchanged.
    notes : dict of str to int
        ``tips_not_finite`` (NaN/inf positions), ``tips_outside_image`` (outside
        ``[0, W] × [0, H]`` px), ``frames_excluded_for_invalid_tip`` (frames left out for them).
    """
    notes = dict.fromkeys(INVALID_TIP_NOTES, 0)
    kept = []
    for frame_no, tips in frames:
        problems = [p for p in (_tip_problem(float(u), float(v), width, height) for u, v, _ in tips) if p]
        for p in problems:
            notes[p] += 1
        if problems:
            notes["frames_excluded_for_invalid_tip"] += 1
        else:
            kept.append((frame_no, tips))
    return kept, notes
