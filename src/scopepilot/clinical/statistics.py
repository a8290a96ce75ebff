"""Table I statistics of tip distances from the image centre (seed 001, Appendix A).

For every tip: ``d = ‖(u − u0, v − v0)‖`` (px) with ``(u0, v0)`` the image centre, and the
ratio ``d / √(u0² + v0²)``. Per case (cumulative, and frames with exactly 1, 2, 3, 4
instruments), per instrument class and for all classes together: the 2nd, 25th, 50th,
75th, 98th percentile (NumPy's default ``linear`` method, i.e. type 7 of Hyndman & Fan)
and the mean. A frame's instrument count is its number of tips. Cases with no tip and
classes with no tip in a case are left out of the table (Table I has no empty rows).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from scopepilot.clinical.records import TipRecords
from scopepilot.clinical.table1 import CASE_NAMES, StatsTable, TableRow

PERCENTILES = (2.0, 25.0, 50.0, 75.0, 98.0)
PERCENTILE_METHOD = "linear"
"""NumPy's default percentile method; stated in the docs and in table.md."""
CASES: tuple[tuple[str, int | None], ...] = (
    (CASE_NAMES["cumulative"], None), (CASE_NAMES["1"], 1), (CASE_NAMES["2"], 2),
    (CASE_NAMES["3"], 3), (CASE_NAMES["4"], 4),
)


def six_statistics(values: np.ndarray) -> tuple[float, ...]:
    """2nd, 25th, 50th, 75th, 98th percentile (linear) and mean of ``values``."""
    p = np.percentile(values, PERCENTILES, method=PERCENTILE_METHOD)
    return (*map(float, p), float(np.mean(values)))


@dataclass
class PooledTips:
    """The tips of many videos in one set of arrays (what the table and figures need).

    Attributes
    ----------
    u, v : ndarray
        Tip positions, px.
    d_px, ratio : ndarray
        Distance from the image centre (px) and distance / half diagonal of its video.
    cls : ndarray of object
        Class name per tip.
    n_in_frame : ndarray of int
        Instruments in the tip's frame.
    class_order : list of str
        Class names in first-seen order over the videos.
    width, height : int or None
        Common image size, None when the videos differ.
    """

    u: np.ndarray
    v: np.ndarray
    d_px: np.ndarray
    ratio: np.ndarray
    cls: np.ndarray
    n_in_frame: np.ndarray
    class_order: list[str]
    width: int | None
    height: int | None


def pool(records: list[TipRecords]) -> PooledTips:
    """Concatenate videos in the given order; ratios use each video's own half diagonal."""
    order: list[str] = []
    for rec in records:
        for c in rec.class_names:
            if c not in order:
                order.append(c)
    sizes = {(r.width, r.height) for r in records}
    w, h = next(iter(sizes)) if len(sizes) == 1 else (None, None)

    def cat(parts, dtype):
        return np.concatenate(parts).astype(dtype) if parts else np.zeros(0, dtype)

    d = [r.distances_px() for r in records]
    return PooledTips(
        u=cat([r.u for r in records], float), v=cat([r.v for r in records], float),
        d_px=cat(d, float),
        ratio=cat([di / np.hypot(r.width / 2, r.height / 2) for di, r in zip(d, records)], float),
        cls=cat([r.class_labels() for r in records], object),
        n_in_frame=cat([r.n_in_frame for r in records], np.int64),
        class_order=order, width=w, height=h,
    )


def case_mask(tips: PooledTips, count: int | None) -> np.ndarray:
    """Tips of the case: all (``count`` None) or those in frames with exactly ``count`` tips."""
    return np.ones(len(tips.d_px), bool) if count is None else tips.n_in_frame == count


def compute_table(records: list[TipRecords], source: str = "scopepilot stats") -> StatsTable:
    """Table I for the tips of ``records``.

    Parameters
    ----------
    records : list of TipRecords
        One per video, in a fixed order (the engine sorts them by name) so that the
        result does not depend on which worker finished first.
    source : str
        Description stored in the table.

    Returns
    -------
    StatsTable
        Per case a px and a ratio row for each class with tips, then "Total" (cumulative
        case) or "Sub-total" (the others), as Table I names them.
    """
    tips = pool(records)
    rows: list[TableRow] = []
    for case_name, count in CASES:
        in_case = case_mask(tips, count)
        if not in_case.any():
            continue
        groups = [(c, in_case & (tips.cls == c)) for c in tips.class_order]
        groups.append(("Total" if count is None else "Sub-total", in_case))
        for inst, mask in groups:
            n = int(mask.sum())
            if n == 0:
                continue
            for kind, values in (("px", tips.d_px), ("ratio", tips.ratio)):
                stats = six_statistics(values[mask])
                rows.append(TableRow(case=case_name, instrument=inst, statistic=kind, n=n,
                                     **dict(zip(("p2", "p25", "p50", "p75", "p98", "mean"), stats))))
    return StatsTable(rows=rows, source=source, width=tips.width, height=tips.height)
