"""The explicit class mapping of ``--classes``: every source class named, in output order.

``--classes Grasper,Bipolar,Hook,Scissors,Clipper,Irrigator,SpecimenBag=drop`` keeps six
classes as indices 0–5 and drops the seventh. ``SRC=DST`` renames (several sources may
merge into one output class), ``SRC=drop`` drops its boxes (the frame stays). A class of the
source that the option does not name is refused: a silent default (keep, or drop) would
either teach the detector an object it must not track or hide a whole instrument.
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass

from scopepilot.datasets.records import DatasetError

#: the target that drops a class
DROP = "drop"


@dataclass(frozen=True)
class ClassMap:
    """Source class → output class (None: dropped), and the output classes in index order."""

    mapping: dict[str, str | None]
    names: tuple[str, ...]

    @classmethod
    def parse(cls, option: str) -> "ClassMap":
        """The map of a ``--classes`` value (``A,B=C,D=drop``); a malformed item is an error naming it.

        >>> m = ClassMap.parse("Grasper,Hook=Tool,Scissors=Tool,SpecimenBag=drop")
        >>> m.names, m.target("Scissors"), m.target("SpecimenBag")
        (('Grasper', 'Tool'), 'Tool', None)
        """
        mapping: dict[str, str | None] = {}
        names: list[str] = []
        for item in (s.strip() for s in option.split(",")):
            if not item:
                continue
            src, _, dst = (p.strip() for p in item.partition("="))
            if not src or ("=" in item and not dst):
                raise DatasetError(f"--classes: {item!r} is not CLASS, CLASS=NEW or CLASS=drop")
            if src in mapping:
                raise DatasetError(f"--classes: {src!r} is named twice")
            dst = dst or src
            mapping[src] = None if dst == DROP else dst
            if dst != DROP and dst not in names:
                names.append(dst)  # output order: first appearance
        if not names:
            raise DatasetError("--classes: no class is kept; name at least one class without =drop")
        return cls(mapping, tuple(names))

    def check(self, found: Counter) -> None:
        """Refuse a source whose classes (``found``: name → box count) are not all named."""
        missing = sorted(c for c in found if c not in self.mapping)
        if missing:
            listing = ", ".join(f"{c} ({n})" for c, n in sorted(found.items(), key=lambda kv: (-kv[1], kv[0])))
            raise DatasetError(f"--classes does not name {', '.join(map(repr, missing))}; the source has "
                               f"{listing} boxes. Name every class, in output order, as CLASS, CLASS=NEW or "
                               "CLASS=drop")

    def target(self, source_class: str) -> str | None:
        """The output class of ``source_class``, None when it is dropped."""
        return self.mapping[source_class]

    def index(self, name: str) -> int:
        """The YOLO class index of the output class ``name``."""
        return self.names.index(name)

    def unused(self, found: Counter) -> list[str]:
        """Classes the option names that the source never uses (reported, not refused)."""
        return [c for c in self.mapping if not found.get(c)]
