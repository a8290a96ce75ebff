"""Tables laid out like seed 001's Table I: loading, validating and writing them.

A table has one row per (case, instrument, statistic) with the six statistics of the
distance from the image centre to the instrument tip: the 2nd, 25th, 50th, 75th and
98th percentile and the mean. ``statistic`` is ``px`` (pixels) or ``ratio`` (distance
divided by the half diagonal ``√(u0² + v0²)``). Seed 001's Table I ships as
``data/table1.csv``, every row exactly as printed; its px rows are pixels at the
inferred 1920×1080 clinical resolution (DESIGN.md §11). ``scopepilot stats`` writes
tables in the same format, with an extra ``n`` column (number of tips in the row).
"""

from __future__ import annotations

import csv
import io
import math
from importlib import resources
from pathlib import Path
from typing import Literal

from pydantic import BaseModel, ConfigDict, field_validator

from scopepilot.clinical.records import MAX_IMAGE_PX
from scopepilot.outputs import atomic_path

STAT_COLUMNS = ("p2", "p25", "p50", "p75", "p98", "mean")
"""The six statistics, in Table I's column order."""
STAT_HEADERS = ("2nd percentile", "25th percentile", "50th percentile",
                "75th percentile", "98th percentile", "mean")
REQUIRED_COLUMNS = ("case", "instrument", "statistic") + STAT_COLUMNS

# Canonical case keys and the names Table I prints for them.
CASE_NAMES = {
    "cumulative": "Cumulative case",
    "1": "One-instrument case",
    "2": "Two-instruments case",
    "3": "Three-instruments case",
    "4": "Four-instruments case",
}
TOTAL_NAMES = ("Total", "Sub-total")
"""Table I calls the all-instrument row "Total" in the cumulative case, "Sub-total" elsewhere."""


class TableError(ValueError):
    """A table file or a row selection is not valid; the message names the field and the fix."""


class TableRow(BaseModel):
    """One line of a Table-I-like table.

    Attributes
    ----------
    case : str
        Case name as printed, e.g. ``"Cumulative case"``.
    instrument : str
        Instrument class, or ``"Total"`` / ``"Sub-total"`` for all instruments together.
    statistic : {"px", "ratio"}
        Unit of the six values: pixels, or distance / half diagonal (dimensionless).
    p2, p25, p50, p75, p98, mean : float
        The statistics of the tip distance from the image centre.
    n : int or None
        Number of tips behind the row (None for the seed table, which does not print it).
    """

    model_config = ConfigDict(frozen=True)

    case: str
    instrument: str
    statistic: Literal["px", "ratio"]
    p2: float
    p25: float
    p50: float
    p75: float
    p98: float
    mean: float
    n: int | None = None

    @field_validator("case", "instrument")
    @classmethod
    def _not_blank(cls, value: str) -> str:
        if not value.strip():
            raise ValueError("must not be empty")
        return value.strip()

    def values(self) -> tuple[float, ...]:
        """The six statistics in column order."""
        return tuple(getattr(self, c) for c in STAT_COLUMNS)


class StatsTable(BaseModel):
    """A whole Table-I-like table.

    Attributes
    ----------
    rows : list of TableRow
        In print order.
    source : str
        Where the table came from (file path or a description), for messages.
    width, height : int or None
        Image size the px rows refer to, when known.
    """

    rows: list[TableRow]
    source: str = "<memory>"
    width: int | None = None
    height: int | None = None

    def cases(self) -> list[str]:
        """Case names in order of first appearance."""
        return list(dict.fromkeys(r.case for r in self.rows))

    def instruments(self, case: str) -> list[str]:
        """Instrument names of one case, in order of first appearance."""
        return list(dict.fromkeys(r.instrument for r in self.rows if r.case == case))

    def resolve_case(self, case: str | None) -> str:
        """Map a user's case choice to the table's case name.

        Accepts the printed name (case-insensitive) or a key: ``cumulative``, ``1``..``4``.
        ``None`` means the cumulative case (or the first case of the table).
        """
        names = self.cases()
        if not names:
            raise TableError(f"table {self.source}: it has no rows")
        if case is None:
            default = CASE_NAMES["cumulative"]
            return default if default in names else names[0]
        wanted = CASE_NAMES.get(case.strip().lower(), case.strip())
        for name in names:
            if name.lower() == wanted.lower():
                return name
        keys = [k for k, v in CASE_NAMES.items() if v in names]
        raise TableError(
            f"--case: unknown case {case!r} in table {self.source}; valid choices: "
            + ", ".join(repr(n) for n in names)
            + (f" (or the keys {', '.join(keys)})" if keys else "")
        )

    def resolve_instrument(self, case: str, instrument: str | None) -> str:
        """Map a user's instrument choice to the table's name; ``None`` or ``total`` = all instruments."""
        names = self.instruments(case)
        if instrument is None or instrument.strip().lower() in ("total", "sub-total", "subtotal"):
            for total in TOTAL_NAMES:
                if total in names:
                    return total
            if instrument is None:
                raise TableError(
                    f"table {self.source}: case {case!r} has no 'Total'/'Sub-total' row; pass "
                    f"--instrument with one of: " + ", ".join(repr(n) for n in names)
                )
        for name in names:
            if name.lower() == instrument.strip().lower():
                return name
        raise TableError(
            f"--instrument: unknown instrument {instrument!r} in case {case!r} of table "
            f"{self.source}; valid choices: " + ", ".join(repr(n) for n in names)
        )

    def row(self, case: str, instrument: str, statistic: str) -> TableRow:
        """The row with exactly these names; :class:`TableError` when it is missing."""
        for r in self.rows:
            if r.case == case and r.instrument == instrument and r.statistic == statistic:
                return r
        raise TableError(
            f"table {self.source}: no {statistic!r} row for case {case!r}, instrument "
            f"{instrument!r}; add it (statistic column 'px' or 'ratio')"
        )


def _parse_float(text: str, where: str, column: str) -> float:
    try:
        value = float(text)
    except (TypeError, ValueError):
        raise TableError(f"{where}: column {column!r} must be a number, got {text!r}") from None
    if math.isnan(value):
        return value  # a stats table writes NaN-free rows, but an empty class may be NaN
    if math.isinf(value) or value < 0:
        raise TableError(f"{where}: column {column!r} is a distance and must be ≥ 0 and finite, "
                         f"got {value}")
    return value


def _parse_count(text: str, where: str) -> int | None:
    """The optional ``n`` column: a whole number ≥ 0, or empty."""
    text = (text or "").strip()
    if not text:
        return None
    if not (text.isascii() and text.isdigit()):
        raise TableError(f"{where}: column 'n' must be a whole number of tips ≥ 0 or empty, got {text!r}")
    return int(text)


def _size_comment(line: str, path: Path) -> dict[str, int]:
    """``# width=W,height=H`` → ``{"width": W, "height": H}`` (other comments: {})."""
    meta = dict(kv.split("=", 1) for kv in line[1:].strip().split(",") if "=" in kv)
    size = {}
    for key in ("width", "height"):
        if key in meta:
            value = meta[key].strip()
            if not (value.isascii() and value.isdigit()) or not 1 <= int(value) <= MAX_IMAGE_PX:
                raise TableError(f"table {path}: comment '# width=…,height=…' has {key}={value!r}; it "
                                 f"must be a whole number of pixels (1 to {MAX_IMAGE_PX}): fix or delete the line")
            size[key] = int(value)
    return size


def _table_lines(path: Path) -> tuple[list[str], dict[str, int]]:
    """The data lines of a table file and the size its comment gives; TableError when unreadable."""
    try:
        text = path.read_text(encoding="utf-8")
    except UnicodeDecodeError:
        raise TableError(f"--table: {path} is not a text CSV (it holds non-UTF-8 bytes); pass the "
                         "table.csv that `scopepilot stats` wrote") from None
    except OSError as e:
        raise TableError(f"--table: {path} cannot be read ({e.strerror}); check its permissions") from None
    size: dict[str, int] = {}
    lines = []
    for line in io.StringIO(text, newline=""):
        if line.startswith("#"):
            size.update(_size_comment(line, path))
        elif line.strip():
            lines.append(line)
    return lines, size


def read_table(path: str | Path) -> StatsTable:
    """Read a Table-I-like CSV.

    Parameters
    ----------
    path : str or Path
        CSV with header ``case,instrument,statistic,p2,p25,p50,p75,p98,mean`` and
        optionally ``n``; lines starting with ``#`` are comments; a comment
        ``# width=W,height=H`` records the image size of the px rows.

    Returns
    -------
    StatsTable

    Raises
    ------
    TableError
        Missing file, missing columns, a bad number or statistic kind; the message
        names the line, the column and the fix.
    """
    path = Path(path)
    if not path.is_file():
        what = "is a folder, not a file" if path.is_dir() else "does not exist"
        raise TableError(f"--table: {str(path)!r} {what}; pass a CSV written by "
                         "`scopepilot stats` (its table.csv) or leave --table out for seed 001's Table I")
    lines, size = _table_lines(path)
    try:
        return _parse_rows(lines, path, size)
    except csv.Error as e:  # e.g. a NUL byte
        raise TableError(f"table {path}: not a readable CSV ({e}); pass the table.csv that "
                         "`scopepilot stats` wrote") from None


def _parse_rows(lines: list[str], path: Path, size: dict[str, int]) -> StatsTable:
    """The rows of a table file's data lines."""
    reader = csv.DictReader(lines)
    header = reader.fieldnames or []
    missing = [c for c in REQUIRED_COLUMNS if c not in header]
    if missing:
        raise TableError(
            f"table {path}: missing column(s) {', '.join(missing)}; the header must be "
            f"{','.join(REQUIRED_COLUMNS)}[,n] (got {','.join(header) or 'nothing'})"
        )
    rows = []
    for i, rec in enumerate(reader, start=2):
        where = f"table {path}, data line {i}"
        kind = (rec["statistic"] or "").strip()
        if kind not in ("px", "ratio"):
            raise TableError(f"{where}: column 'statistic' must be 'px' or 'ratio', got {kind!r}")
        if not (rec["case"] or "").strip() or not (rec["instrument"] or "").strip():
            raise TableError(f"{where}: columns 'case' and 'instrument' must not be empty")
        rows.append(TableRow(
            case=rec["case"], instrument=rec["instrument"], statistic=kind,
            n=_parse_count(rec.get("n"), where),
            **{c: _parse_float(rec[c], where, c) for c in STAT_COLUMNS},
        ))
    if not rows:
        raise TableError(f"table {path}: no data rows")
    return StatsTable(rows=rows, source=str(path), width=size.get("width"), height=size.get("height"))


def seed_table() -> StatsTable:
    """Seed 001's Table I as printed (px rows at the inferred 1920×1080)."""
    ref = resources.files("scopepilot.clinical") / "data" / "table1.csv"
    with resources.as_file(ref) as p:
        table = read_table(p)
    return table.model_copy(update={"source": "seed 001 Table I", "width": 1920, "height": 1080})


def load_table(path: str | Path | None = None) -> StatsTable:
    """The table at ``path``, or seed 001's Table I when ``path`` is None."""
    return seed_table() if path is None else read_table(path)


def _fmt(value: float, digits: int) -> str:
    if math.isnan(value):
        return "nan"
    return f"{value:.{digits}f}"


def write_table_csv(table: StatsTable, path: str | Path) -> None:
    """Write ``table`` as CSV (px rows 2 decimals, ratio rows 4; ``n`` column; size comment), atomically."""
    with atomic_path(Path(path)) as tmp, tmp.open("w", newline="", encoding="utf-8") as f:
        if table.width and table.height:
            f.write(f"# width={table.width},height={table.height}\n")
        w = csv.writer(f, lineterminator="\n")
        w.writerow(list(REQUIRED_COLUMNS) + ["n"])
        for r in table.rows:
            digits = 2 if r.statistic == "px" else 4
            w.writerow([r.case, r.instrument, r.statistic,
                        *(_fmt(v, digits) for v in r.values()), "" if r.n is None else r.n])


def table_markdown(table: StatsTable, title: str | None = None) -> str:
    """Markdown laid out like Table I: per instrument a px line, then its ratio line."""
    out = []
    if title:
        out += [f"### {title}", ""]
    out.append("| Case | Instrument | n | " + " | ".join(STAT_HEADERS) + " |")
    out.append("|---|---|---:|" + "---:|" * len(STAT_HEADERS))
    last_case = None
    last_inst = None
    for r in table.rows:
        case = r.case if r.case != last_case else ""
        inst = r.instrument if (r.case, r.instrument) != last_inst else ""
        unit = "px" if r.statistic == "px" else "ratio"
        digits = 2
        n = "" if (r.n is None or inst == "") else str(r.n)
        out.append(f"| {case} | {inst} ({unit}) | {n} | "
                   + " | ".join(_fmt(v, digits) for v in r.values()) + " |")
        last_case, last_inst = r.case, (r.case, r.instrument)
    return "\n".join(out) + "\n"
