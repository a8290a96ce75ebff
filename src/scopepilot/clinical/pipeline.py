"""``scopepilot stats`` as a function: SOURCE → tips → Table I, figures and Appendix G advice."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Literal

from pydantic import BaseModel

from scopepilot.clinical.appendix_g import ParameterAdvice, advice_text, recommend_parameters
from scopepilot.clinical.engine import EngineConfig, ProgressSink, RunResult, run_units
from scopepilot.clinical.figures import write_case_figures
from scopepilot.clinical.statistics import PERCENTILE_METHOD, compute_table, pool
from scopepilot.clinical.table1 import StatsTable, table_markdown, write_table_csv
from scopepilot.clinical.sources import discover

CACHE_DIRNAME = "cache"


class StatsReport(BaseModel):
    """What a stats run did (also written as ``report.json``).

    Attributes
    ----------
    source : str
    kind : str
    videos, videos_from_cache, videos_computed : int
    frames, tips : int
        Counted frames and tips over all videos.
    frames_by_count : dict of str to int
        Counted frames with exactly k tips ("0", "1", ...).
    frames_over_4 : int
        Frames with more than 4 tips: in the cumulative case only.
    notes : dict of str to int
        Summed source counters (e.g. ``headpoints_without_id``).
    failed : dict of str to str
        Videos that failed (no table is written when any failed).
    advice : ParameterAdvice or None
        Appendix G for the source's resolution (None when the videos differ in size).
    files : list of str
        Files written.
    """

    source: str
    kind: str
    videos: int
    videos_from_cache: int
    videos_computed: int
    frames: int
    tips: int
    frames_by_count: dict[str, int]
    frames_over_4: int
    notes: dict[str, int]
    failed: dict[str, str]
    advice: ParameterAdvice | None = None
    files: list[str] = []


def summarize(source: str, kind: str, result: RunResult) -> StatsReport:
    """Counts of a run (frames, tips, per-count frames, summed notes)."""
    by_count: dict[int, int] = {}
    notes: dict[str, int] = {}
    for rec in result.records:
        for k, n in rec.frames_by_count.items():
            by_count[k] = by_count.get(k, 0) + n
        for k, n in rec.notes.items():
            notes[k] = notes.get(k, 0) + n
    return StatsReport(
        source=source, kind=kind, videos=len(result.records) + len(result.failed),
        videos_from_cache=len(result.from_cache), videos_computed=len(result.computed),
        frames=sum(by_count.values()), tips=sum(len(r.u) for r in result.records),
        frames_by_count={str(k): by_count[k] for k in sorted(by_count)},
        frames_over_4=sum(n for k, n in by_count.items() if k > 4),
        notes=notes, failed=result.failed,
    )


def run_stats(source: str | Path, out: str | Path, kind: str = "auto", width: int | None = None,
              height: int | None = None, config: EngineConfig | None = None,
              detector_factory=None, progress: ProgressSink | None = None,
              ratio_50: Literal["percentile", "mean"] = "percentile",
              figures: bool = True, use_cache: bool = True) -> tuple[StatsReport, StatsTable | None]:
    """Compute Table I of a SOURCE and write it to ``out``.

    Writes ``table.csv``, ``table.md``, ``params.txt`` / ``params.json`` (Appendix G for
    the source's resolution), ``positions_<case>.png`` / ``distance_<case>.png``,
    ``report.json``, and the per-video cache ``out/cache/``. When a video fails, the
    finished ones stay cached, ``report.json`` lists the failures and no table is
    written (a table of part of the data would look complete); the returned table is None.

    Parameters
    ----------
    source, kind, width, height, detector_factory
        See :func:`scopepilot.clinical.sources.discover`.
    out : path
        Output folder (created).
    config : EngineConfig, optional
        Engine and workers; its ``cache_dir`` is set to ``out/cache`` unless ``use_cache`` is False.
    progress : ProgressSink, optional
    ratio_50 : {"percentile", "mean"}
        For the Appendix G advice.
    figures : bool
        Write the PNG figures.
    """
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    units = discover(source, kind, width, height, detector_factory)
    config = (config or EngineConfig()).model_copy(
        update={"cache_dir": out / CACHE_DIRNAME if use_cache else None})
    result = run_units(units, config, progress)
    report = summarize(str(source), units[0].kind, result)
    files: list[Path] = []
    table = None
    if not result.failed:
        table = compute_table(result.records, source=f"scopepilot stats {source}")
        if not table.rows:
            report.failed["<all>"] = "no tips found in any counted frame; nothing to tabulate"
            table = None
    if table is not None:
        write_table_csv(table, out / "table.csv")
        files.append(out / "table.csv")
        if table.width and table.height:
            report.advice = recommend_parameters(table, table.width, table.height, ratio_50=ratio_50)
            (out / "params.txt").write_text(advice_text(report.advice) + "\n")
            (out / "params.json").write_text(report.advice.model_dump_json(indent=2) + "\n")
            files += [out / "params.txt", out / "params.json"]
        md = [f"# Tip distances from the image centre: {source}", "",
              f"{report.videos} video(s), {report.frames} counted frames, {report.tips} tips; "
              f"image {table.width}x{table.height} px" if table.width else "mixed image sizes",
              "",
              f"Percentiles: numpy `{PERCENTILE_METHOD}` method. Ratio = distance / half "
              "diagonal sqrt(u0^2 + v0^2). Case k = frames with exactly k tips.", "",
              table_markdown(table)]
        if report.advice is not None:
            md += ["## Appendix G", "", "```", advice_text(report.advice), "```", ""]
        (out / "table.md").write_text("\n".join(md))
        files.append(out / "table.md")
        if figures:
            files += write_case_figures(pool(result.records), out)
    report.files = [str(f) for f in files]
    (out / "report.json").write_text(report.model_dump_json(indent=2) + "\n")
    return report, table
