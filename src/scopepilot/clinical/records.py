"""Tip positions of one video (or label sequence): the unit that sources produce and the cache stores."""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np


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
        Counters the run reports (e.g. ``annotations_without_id``).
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

    @classmethod
    def from_frames(cls, name: str, width: int, height: int, class_names: list[str],
                    frames: list[tuple[int, list[tuple[float, float, int]]]],
                    notes: dict[str, int] | None = None) -> "TipRecords":
        """Build from ``[(frame_number, [(u, v, class_index), ...]), ...]`` of counted frames."""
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
                   frames_by_count=by_count, notes=dict(notes or {}))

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
                    notes=self.notes)
        tmp = path.with_name(path.name + f".tmp{os.getpid()}.npz")
        np.savez(tmp, u=self.u, v=self.v, class_index=self.class_index,
                 n_in_frame=self.n_in_frame, frame=self.frame, meta=np.asarray(json.dumps(meta)))
        os.replace(tmp, path)

    @classmethod
    def load(cls, path: Path) -> tuple["TipRecords", str]:
        """Read a cached file; returns the records and the fingerprint they were made with."""
        with np.load(path, allow_pickle=False) as z:
            meta = json.loads(str(z["meta"]))
            rec = cls(name=meta["name"], width=int(meta["width"]), height=int(meta["height"]),
                      u=z["u"], v=z["v"], class_index=z["class_index"], n_in_frame=z["n_in_frame"],
                      frame=z["frame"], class_names=list(meta["class_names"]),
                      frames_by_count={int(k): int(v) for k, v in meta["frames_by_count"].items()},
                      notes={k: int(v) for k, v in meta["notes"].items()})
        return rec, meta["fingerprint"]
