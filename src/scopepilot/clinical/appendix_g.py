"""Recommended ranges of the speed-law parameters r, R, K and V_max (seed 001, Appendix G).

With the half diagonal ``D = √(u0² + v0²)`` of a ``2·u0 × 2·v0`` image (G.1, G.2)::

    ratio_0.02 · D ≤ r ≤ ratio_0.5 · D,        r < R ≤ ratio_0.98 · D

where the ratios are a row of a Table-I-like table (distance / half diagonal):
``ratio_0.02`` the 2nd percentile, ``ratio_0.98`` the 98th, and ``ratio_0.5`` "the 50th
percentile or the mean" (both offered). The ratios are taken from the table's printed
*ratio* rows, which is the seed's rule; Table I rounds them to 2 digits (its px rows
divided by 1101.45, the half diagonal of 1920×1080, reproduce them after rounding).
K: ``0 < K < 10``, little effect. V_max: above the fastest instrument tip, which the
seed bounds by 300 mm/s.

The advice is bounded by the image: a tip in the image is at most ``D`` from its centre,
so every ratio lies in ``[0, 1]`` and ``R ≤ D``. A table whose ratio row leaves ``[0, 1]``
describes tips outside the image (bad labels, or the wrong image size) and is refused
rather than turned into radii no image has. ``scopepilot stats`` never writes such a row:
it leaves frames with impossible tips out (:mod:`scopepilot.clinical.records`).
"""

from __future__ import annotations

import math
from typing import Literal

from pydantic import BaseModel, ConfigDict

from scopepilot.clinical.records import MAX_IMAGE_PX
from scopepilot.clinical.table1 import StatsTable, TableError, TableRow

K_RANGE = (0.0, 10.0)
"""Open interval of the ramp shape K (Appendix G: "greater than zero and less than 10")."""
INSTRUMENT_SPEED_BOUND_M_S = 0.300
"""Seed 001: a surgical instrument tip does not exceed 300 mm/s (m/s here)."""


class ParameterAdvice(BaseModel):
    """Appendix G's recommendation for one image size and one table row.

    Attributes
    ----------
    width, height : int
        Image size, px.
    half_diagonal_px : float
        ``D = √(u0² + v0²)``, px.
    case, instrument : str
        The table row the ratios come from.
    ratio_50_from : {"percentile", "mean"}
        Which statistic served as ``ratio_0.5``.
    ratio_02, ratio_50, ratio_98 : float
        The ratios used (dimensionless).
    r_min_px, r_max_px : float
        ``ratio_0.02·D ≤ r ≤ ratio_0.5·D``, px.
    R_min_px_exclusive, R_max_px : float
        ``r < R ≤ ratio_0.98·D``: R must exceed the chosen r (at least ``r_min_px``), px;
        ``R_max_px ≤ half_diagonal_px`` always.
    K_open_interval : tuple of float
        ``0 < K < 10``.
    v_max_min_m_s : float
        V_max must exceed the fastest instrument; the seed bounds it by this speed (m/s).
    table_source : str
        Which table the ratios came from.
    notes : list of str
        How the numbers were obtained, in words.
    """

    model_config = ConfigDict(frozen=True)

    width: int
    height: int
    half_diagonal_px: float
    case: str
    instrument: str
    ratio_50_from: Literal["percentile", "mean"]
    ratio_02: float
    ratio_50: float
    ratio_98: float
    r_min_px: float
    r_max_px: float
    R_min_px_exclusive: float
    R_max_px: float
    K_open_interval: tuple[float, float] = K_RANGE
    v_max_min_m_s: float = INSTRUMENT_SPEED_BOUND_M_S
    table_source: str
    notes: list[str]


def half_diagonal(width: int, height: int) -> float:
    """``√(u0² + v0²)`` with ``u0 = width/2``, ``v0 = height/2`` (px)."""
    return math.hypot(width / 2.0, height / 2.0)


def recommend_parameters(
    table: StatsTable,
    width: int,
    height: int,
    case: str | None = None,
    instrument: str | None = None,
    ratio_50: Literal["percentile", "mean"] = "percentile",
) -> ParameterAdvice:
    """Appendix G's ranges of r and R for an image of ``width × height`` px.

    Parameters
    ----------
    table : StatsTable
        Seed 001's Table I (:func:`scopepilot.clinical.table1.seed_table`) or a table
        written by ``scopepilot stats``.
    width, height : int
        Image size, px; whole numbers from 1 to :data:`MAX_IMAGE_PX`.
    case : str, optional
        Case name or key (``cumulative``, ``1``..``4``); default the cumulative case.
    instrument : str, optional
        Instrument class; default the case's "Total"/"Sub-total" row.
    ratio_50 : {"percentile", "mean"}
        Which statistic is ``ratio_0.5`` (the seed allows either).

    Returns
    -------
    ParameterAdvice

    Raises
    ------
    TableError
        A size out of range, unknown case or instrument (valid choices listed), a row
        without ratio line, a ratio row whose percentiles are not ordered or leave [0, 1].
    """
    for name, value in (("width", width), ("height", height)):
        if not isinstance(value, int) or isinstance(value, bool) or not 1 <= value <= MAX_IMAGE_PX:
            raise TableError(f"--{name}: image {name} must be a positive integer number of pixels "
                             f"(1 to {MAX_IMAGE_PX}), got {value!r}")
    if ratio_50 not in ("percentile", "mean"):
        raise TableError(f"--ratio-50: must be 'percentile' or 'mean', got {ratio_50!r}")
    case_name = table.resolve_case(case)
    inst_name = table.resolve_instrument(case_name, instrument)
    row: TableRow = table.row(case_name, inst_name, "ratio")
    r50 = row.p50 if ratio_50 == "percentile" else row.mean
    if any(math.isnan(v) for v in (row.p2, r50, row.p98)):
        raise TableError(f"table {table.source}: row {case_name!r}/{inst_name!r} has no data (NaN); "
                         "pick another --case/--instrument")
    if not row.p2 <= r50 <= row.p98:
        raise TableError(
            f"table {table.source}: row {case_name!r}/{inst_name!r} has ratio_0.02={row.p2}, "
            f"ratio_0.5={r50}, ratio_0.98={row.p98}, not ordered; fix the table's ratio row"
        )
    if row.p98 > 1.0:  # p2 <= p50 <= p98 and p2 >= 0 are checked above and by the table reader
        raise TableError(
            f"table {table.source}: row {case_name!r}/{inst_name!r} has ratio_0.98={row.p98}, beyond 1 "
            "(the half diagonal): its tips lie outside the image, so its radii would too; "
            "recompute the table with `scopepilot stats` (it leaves such tips out) or fix the row"
        )
    if not row.p98 > row.p2:  # every tip at one distance: no r < R fits between p2 and p98
        raise TableError(
            f"table {table.source}: row {case_name!r}/{inst_name!r} has no spread (ratio_0.02 = ratio_0.98 = "
            f"{row.p98:g}): the tips sit at one distance from the centre, so Appendix G's ranges are empty "
            "(r < R <= r); use labels of more varied motion, or seed 001's Table I (omit --table)"
        )
    d = half_diagonal(width, height)
    notes = [
        f"D = sqrt(({width}/2)^2 + ({height}/2)^2) = {d:.2f} px",
        f"ratios from the ratio row of {case_name!r} / {inst_name!r} in {table.source} "
        "(the seed's rule: the table's printed ratio rows are used, not px rows rescaled)",
        f"ratio_0.5 is the {'50th percentile' if ratio_50 == 'percentile' else 'mean'}"
        f" ({row.p50:g} percentile, {row.mean:g} mean)",
    ]
    if table.source == "seed 001 Table I":
        notes.append("Table I prints ratios rounded to 2 digits; its px rows (1920x1080 clinical "
                     "video, inferred) divided by 1101.45 px reproduce them")
    return ParameterAdvice(
        width=width, height=height, half_diagonal_px=d,
        case=case_name, instrument=inst_name, ratio_50_from=ratio_50,
        ratio_02=row.p2, ratio_50=r50, ratio_98=row.p98,
        r_min_px=row.p2 * d, r_max_px=r50 * d,
        R_min_px_exclusive=row.p2 * d, R_max_px=row.p98 * d,
        table_source=table.source, notes=notes,
    )


def advice_text(advice: ParameterAdvice) -> str:
    """Human-readable advice, as ``scopepilot params`` prints it."""
    a = advice
    lines = [
        f"Appendix G parameter advice for {a.width}x{a.height} px "
        f"(half diagonal D = {a.half_diagonal_px:.2f} px)",
        f"  row: {a.case} / {a.instrument}  (table: {a.table_source})",
        f"  ratio_0.02 = {a.ratio_02:g}, ratio_0.5 ({a.ratio_50_from}) = {a.ratio_50:g}, "
        f"ratio_0.98 = {a.ratio_98:g}",
        f"  r : {a.r_min_px:.2f} px <= r <= {a.r_max_px:.2f} px   "
        f"(ratio_0.02*D <= r <= ratio_0.5*D)",
        f"  R : r < R <= {a.R_max_px:.2f} px   (so R in ({a.R_min_px_exclusive:.2f}, "
        f"{a.R_max_px:.2f}] px at the smallest r; R must exceed the r you choose)",
        f"  K : 0 < K < 10; it has little effect (seed 001), choose by preference",
        f"  V_max : above the fastest instrument tip; the seed bounds tip speed by "
        f"{a.v_max_min_m_s * 1000:.0f} mm/s, so V_max >= {a.v_max_min_m_s:.3f} m/s "
        "tracks any instrument",
        "  notes:",
    ]
    lines += [f"   - {n}" for n in a.notes]
    return "\n".join(lines)
