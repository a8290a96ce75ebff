"""The whole import: read the source, map classes, clip boxes, split by group, write the YOLO layout.

Everything is read and checked before the first file is written (:func:`plan_import`), so
a bad annotation, an unnamed class or a leaking split is refused with nothing written;
:func:`write_import` then only copies and writes.
"""

from __future__ import annotations

from collections import Counter, defaultdict
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

from scopepilot.datasets.boxes import clip_box
from scopepilot.datasets.classes import ClassMap
from scopepilot.datasets.layout import prepare, write_data_yaml, write_frame, write_report, yolo_row
from scopepilot.datasets.records import DatasetError, Frame, Source
from scopepilot.datasets.split import (DEFAULT_GROUP, SPLITS, SplitSpec, assign, compile_group, group_of,
                                      source_splits)

FORMATS = ("voc", "coco", "yolo")


@dataclass
class PlannedFrame:
    """A frame, the split it goes to and its YOLO rows."""

    frame: Frame
    split: str
    rows: list[str]


@dataclass
class Plan:
    """What :func:`write_import` writes, and the report it writes with it."""

    frames: list[PlannedFrame]
    names: tuple[str, ...]
    report: dict = field(default_factory=dict)


def read_source(source: Path, fmt: str) -> Source:
    """The frames of ``source`` read by the ``fmt`` reader."""
    if fmt == "voc":
        from scopepilot.datasets.voc import read_voc
        return read_voc(source)
    if fmt == "coco":
        from scopepilot.datasets.coco import read_coco
        return read_coco(source)
    if fmt == "yolo":
        from scopepilot.datasets.yolo import read_yolo
        return read_yolo(source)
    raise DatasetError(f"--format: {fmt!r} is not one of {', '.join(FORMATS)}")


def source_root(source: Path, fmt: str) -> Path:
    """The folder holding everything the import reads (an --out must lie outside it)."""
    if fmt == "coco":
        from scopepilot.datasets.coco import source_root as coco_root
        return coco_root(Path(source))
    return Path(source)


def _split_of_groups(frames: list[Frame], spec: SplitSpec) -> dict[str, str | None]:
    """Group → split: the user's lists, else (YOLO) the source's folders, checked for leaks."""
    if spec.given:
        return assign(Counter(f.group for f in frames), spec)
    if all(f.split is not None for f in frames):
        return source_splits(frames)
    raise DatasetError("no split given: assign every group (video) with --train, --val and optionally --test, "
                       "e.g. --train v01-v06 --val v07 --test v08")


def _check_names(frames: list[Frame]) -> None:
    """Refuse two frames that would write the same file (same stem)."""
    seen: dict[str, Path] = {}
    for f in frames:
        if f.name in seen:
            raise DatasetError(f"{f.image} and {seen[f.name]} would both be written as {f.name}; "
                               "rename one (output files keep the source's file names)")
        seen[f.name] = f.image


class _Tally:
    """The counts of the report, per split."""

    def __init__(self, names: tuple[str, ...]) -> None:
        self.names = names
        self.frames: Counter = Counter()
        self.empty: Counter = Counter()
        self.boxes: dict[str, Counter] = defaultdict(Counter)
        self.dropped: dict[str, Counter] = defaultdict(Counter)
        self.clipped: Counter = Counter()
        self.degenerate: Counter = Counter()

    def split_report(self, split: str, groups: list[str]) -> dict:
        boxes = {n: self.boxes[split][n] for n in self.names}
        return {"groups": groups, "frames": self.frames[split], "frames_without_box": self.empty[split],
                "boxes": boxes, "boxes_total": sum(boxes.values()),
                "dropped_boxes": dict(sorted(self.dropped[split].items())),
                "clipped_boxes": self.clipped[split], "degenerate_boxes": self.degenerate[split]}


def _rows(frame: Frame, split: str, classes: ClassMap, tally: _Tally) -> list[str]:
    """The YOLO rows of one frame: dropped classes out, boxes clipped, zero-area ones out (all counted)."""
    rows = []
    for box in frame.boxes:
        target = classes.target(box.cls)
        if target is None:
            tally.dropped[split][box.cls] += 1
            continue
        clipped, changed = clip_box(box, frame.width, frame.height)
        if clipped is None:
            tally.degenerate[split] += 1
            continue
        tally.clipped[split] += changed
        tally.boxes[split][target] += 1
        rows.append(yolo_row(classes.index(target), clipped, frame.width, frame.height))
    tally.frames[split] += 1
    tally.empty[split] += not rows
    return rows


def plan_import(source: Path, fmt: str, classes: ClassMap, spec: SplitSpec, group: str | None = None) -> Plan:
    """Read and check ``source``; everything :func:`write_import` needs, with the report.

    Raises
    ------
    DatasetError
        On any malformed file, size mismatch, unnamed class, name clash or leaking split.
    """
    pattern = DEFAULT_GROUP if group is None else group
    rx = compile_group(pattern)
    read = read_source(Path(source), fmt)
    frames = [f.with_group(group_of(f, rx)) for f in read.frames]
    found = Counter(b.cls for f in frames for b in f.boxes)
    classes.check(found)
    where = _split_of_groups(frames, spec)
    kept = [f for f in frames if where[f.group] is not None]
    _check_names(kept)
    tally = _Tally(classes.names)
    planned = [PlannedFrame(f, where[f.group], _rows(f, where[f.group], classes, tally)) for f in kept]
    groups = {s: sorted(g for g, w in where.items() if w == s) for s in SPLITS}
    for s in ("train", "val"):
        if not tally.frames[s]:
            raise DatasetError(f"the {s} split is empty; Ultralytics trains from train and validates on val: "
                               f"assign at least one group with --{s}")
    per_group = Counter(f.group for f in frames)
    report = {
        "source": str(Path(source).resolve()), "format": fmt,
        "classes": dict(classes.mapping), "names": dict(enumerate(classes.names)),
        "classes_not_found": classes.unused(found), "group": pattern,
        "groups": {g: {"split": where[g], "frames": per_group[g]} for g in sorted(per_group)},
        "splits": {s: tally.split_report(s, groups[s]) for s in SPLITS if tally.frames[s]},
        "dropped": {"boxes_by_class": dict(sorted(sum(tally.dropped.values(), Counter()).items())),
                    "degenerate_boxes": sum(tally.degenerate.values()),
                    "groups": {g: per_group[g] for g, w in where.items() if w is None}},
        "clipped_boxes": sum(tally.clipped.values()),
        "notes": read.notes,
    }
    return Plan(planned, classes.names, report)


def write_import(plan: Plan, out: Path, link: bool = True,
                 progress: Callable[[int, int], None] | None = None) -> dict:
    """Write ``plan`` into ``out``; returns the final report (``status`` ``"ok"``, ``"interrupted"`` or ``"failed"``).

    A :class:`KeyboardInterrupt` (Ctrl-C, or SIGTERM under
    :func:`~scopepilot.outputs.sigterm_as_interrupt`) stops after the frame being written:
    ``import.json`` then says ``"interrupted"`` with the frames written, and there is no
    ``data.yaml``. The caller holds the :class:`~scopepilot.outputs.OutputLock`.
    """
    out = Path(out)
    prepare(out)
    placed: Counter = Counter()
    report = {**plan.report, "out": str(out.resolve()), "status": "running"}
    write_report(out, report)
    try:
        for k, p in enumerate(plan.frames):
            placed[write_frame(out, p.split, p.frame.image, p.rows, link)] += 1
            if progress is not None:
                progress(k + 1, len(plan.frames))
        splits = [s for s in SPLITS if s in plan.report["splits"]]
        data_yaml = write_data_yaml(out, plan.names, splits)
        status, extra = "ok", {"data_yaml": str(data_yaml.resolve())}
    except KeyboardInterrupt:
        status, extra = "interrupted", {}
    except OSError as err:  # disk full, permission: the folder says so rather than looking finished
        status, extra = "failed", {"error": f"{type(err).__name__}: {err}"}
    report.update(status=status, frames_written=sum(placed.values()), images=dict(placed), **extra)
    write_report(out, report)
    return report
