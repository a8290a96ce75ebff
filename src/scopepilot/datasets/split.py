"""The split by group (the video), never by frame.

Consecutive frames of one video are near-duplicates: a frame split puts the same scene on
both sides and inflates every validation score. Each frame's group is taken from its file
name by ``--group`` (one capture group; default the prefix before the first underscore,
``v01_000025.jpg`` → ``v01``), and whole groups are assigned to ``--train``, ``--val`` and
``--test``. A group named in two splits is refused; a group in none is refused, listed,
unless ``--rest`` says where it goes (``drop``, ``train``, ``val`` or ``test``).

Lists take names and ranges: ``v01-v06,v09`` is v01 … v06 and v09 (a range keeps the
first end's zero padding; an item that is itself a group name is never read as a range).
"""

from __future__ import annotations

import re
from collections import Counter, defaultdict
from dataclasses import dataclass

from scopepilot.datasets.records import DatasetError, Frame

#: the default ``--group``: the file name's prefix before the first underscore
DEFAULT_GROUP = r"^([^_]+)_"
SPLITS = ("train", "val", "test")
REST_CHOICES = ("error", "drop", *SPLITS)
_RANGE = re.compile(r"^(?P<prefix>\D*)(?P<a>\d+)-(?P=prefix)(?P<b>\d+)$")


def compile_group(pattern: str) -> re.Pattern:
    """``--group`` compiled; it must be a valid regular expression with exactly one capture group."""
    try:
        rx = re.compile(pattern)
    except re.error as err:
        raise DatasetError(f"--group: '{pattern}' is not a valid regular expression ({err})") from None
    if rx.groups != 1:
        raise DatasetError(f"--group: '{pattern}' has {rx.groups} capture groups; give exactly one, "
                           "the part of the file name that names the video, e.g. '^([^_]+)_'")
    return rx


def group_of(frame: Frame, rx: re.Pattern) -> str:
    """The group key of ``frame``: ``rx`` searched in its image's file name."""
    m = rx.search(frame.image.name)
    if m is None or not m.group(1):
        raise DatasetError(f"--group: '{rx.pattern}' finds no group in the file name {frame.image.name} "
                           f"({frame.image}); give a --group that matches every file name")
    return m.group(1)


def expand(option: str, known: set[str], flag: str) -> list[str]:
    """The groups of one ``--train``/``--val``/``--test`` value, ranges expanded, in order.

    ``known`` are the groups found: an item that is one of them is taken as written.

    >>> expand("v01-v03,v08", set(), "--train")
    ['v01', 'v02', 'v03', 'v08']
    >>> expand("2021-2022", {"2021-2022"}, "--val")
    ['2021-2022']
    """
    groups: list[str] = []
    for item in (s.strip() for s in option.split(",")):
        if not item:
            continue
        m = _RANGE.match(item)
        if item in known or m is None:
            groups.append(item)
            continue
        a, b = int(m["a"]), int(m["b"])
        if b < a:
            raise DatasetError(f"{flag}: the range {item!r} runs backwards")
        groups += [f"{m['prefix']}{n:0{len(m['a'])}d}" for n in range(a, b + 1)]
    return groups


@dataclass(frozen=True)
class SplitSpec:
    """The user's split: group lists per split (None where not given) and where the rest goes."""

    train: str | None = None
    val: str | None = None
    test: str | None = None
    rest: str = "error"

    @property
    def given(self) -> bool:
        """Whether any of ``--train``/``--val``/``--test`` was given (a re-split)."""
        return any(v is not None for v in (self.train, self.val, self.test))


def assign(counts: Counter, spec: SplitSpec) -> dict[str, str | None]:
    """Group → split (None: dropped by ``--rest drop``) from the user's lists.

    ``counts`` holds the frames per group found. A group named twice, a named group with no
    frame (a typo would leave a split silently empty) and, with ``--rest error``, a group
    named nowhere are errors.
    """
    known = set(counts)
    where: dict[str, str] = {}
    for split in SPLITS:
        flag = f"--{split}"
        for g in expand(getattr(spec, split) or "", known, flag):
            if g not in known:
                raise DatasetError(f"{flag}: no frame is in group {g!r}; the groups found are {_listing(counts)}")
            if g in where and where[g] != split:
                raise DatasetError(f"group {g!r} is in both --{where[g]} and {flag}: one video on both sides "
                                   "leaks near-duplicate frames into the score; put it in one split")
            where[g] = split
    rest = sorted(known - set(where))
    if rest and spec.rest == "error":
        raise DatasetError(f"groups {', '.join(rest)} are in no split; add them to --train/--val/--test or give "
                           "--rest drop (or --rest train|val|test)")
    return {g: where.get(g, None if spec.rest == "drop" else spec.rest) for g in sorted(known)}


def source_splits(frames: list[Frame]) -> dict[str, str]:
    """Group → split as the source's folders have it; a group in two source splits is refused (a leak)."""
    seen: dict[str, Counter] = defaultdict(Counter)
    for f in frames:
        seen[f.group][f.split] += 1
    for g, per in sorted(seen.items()):
        if len(per) > 1:
            parts = " and ".join(f"{s} ({n} frames)" for s, n in sorted(per.items()))
            raise DatasetError(f"group {g!r} is in {parts} of the source: one video on both sides leaks "
                               "near-duplicate frames into the score; re-split by group with --train/--val/--test")
    return {g: next(iter(per)) for g, per in sorted(seen.items())}


def _listing(counts: Counter) -> str:
    """``v01 (148), v02 (266) …`` for error messages."""
    return ", ".join(f"{g} ({n})" for g, n in sorted(counts.items()))
