"""``scopepilot stats`` as a function: SOURCE → tips → Table I, figures and Appendix G advice."""

from __future__ import annotations

import contextlib
import json
from pathlib import Path
from typing import Literal

from pydantic import BaseModel

from scopepilot.clinical.appendix_g import ParameterAdvice, advice_text, recommend_parameters
from scopepilot.clinical.engine import EngineConfig, ProgressSink, RunInterrupted, RunResult, run_units
from scopepilot.clinical.figures import write_case_figures
from scopepilot.clinical.statistics import PERCENTILE_METHOD, compute_table, pool
from scopepilot.clinical.table1 import StatsTable, TableError, table_markdown, write_table_csv
from scopepilot.clinical.sources import discover
from scopepilot.outputs import OutputLock, atomic_write_text, check_output_dir

CACHE_DIRNAME = "cache"
REPORT_NAME = "report.json"


class StatsReport(BaseModel):
    """What a stats run did (also written as ``report.json``).

    Attributes
    ----------
    source : str
    kind : str
    status : {"complete", "partial", "failed", "interrupted"}
        ``partial``: the table is written but some videos are truncated (see ``partial``);
        ``failed``: a video failed or no tip was found, no table; ``interrupted``: Ctrl-C or
        SIGTERM, no table, the finished videos are cached and ``pending`` lists the rest.
    videos, videos_from_cache, videos_computed : int
    frames, tips : int
        Counted frames and tips over all videos.
    frames_by_count : dict of str to int
        Counted frames with exactly k tips ("0", "1", ...).
    frames_over_4 : int
        Frames with more than 4 tips: in the cumulative case only.
    notes : dict of str to int
        Summed source counters (e.g. ``headpoints_without_id``, ``tips_outside_image``).
    failed : dict of str to str
        Videos that failed (no table is written when any failed).
    bad_input : list of str
        The failed videos whose file is at fault (fix the file; rerunning alone will not
        help); ``"<all>"`` when every tip was left out as outside the image.
    partial : dict of str to str
        Videos counted only in part, and why (e.g. truncated: frames decoded of frames declared).
    excluded : dict of str to str
        Videos with frames left out for an impossible tip (outside the image, NaN/inf), and how many.
    pending : list of str
        Videos not finished when the run was interrupted.
    advice : ParameterAdvice or None
        Appendix G for the source's resolution (None when the videos differ in size, or when
        the tips give no advice: see ``no_advice``).
    no_advice : str or None
        Why no Appendix G advice was written although the size is known (e.g. every tip at
        one distance from the centre: no r < R fits).
    files : list of str
        Files written.
    """

    source: str
    kind: str
    status: Literal["complete", "partial", "failed", "interrupted"] = "complete"
    videos: int
    videos_from_cache: int
    videos_computed: int
    frames: int
    tips: int
    frames_by_count: dict[str, int]
    frames_over_4: int
    notes: dict[str, int]
    failed: dict[str, str]
    bad_input: list[str] = []
    partial: dict[str, str] = {}
    excluded: dict[str, str] = {}
    pending: list[str] = []
    advice: ParameterAdvice | None = None
    no_advice: str | None = None
    files: list[str] = []

    def excluded_tips(self) -> int:
        """Tips left out for an impossible position (NaN/inf or outside the image)."""
        return self.notes.get("tips_not_finite", 0) + self.notes.get("tips_outside_image", 0)


def summarize(source: str, kind: str, result: RunResult) -> StatsReport:
    """Counts of a run (frames, tips, per-count frames, summed notes, partial videos)."""
    by_count: dict[int, int] = {}
    notes: dict[str, int] = {}
    for rec in result.records:
        for k, n in rec.frames_by_count.items():
            by_count[k] = by_count.get(k, 0) + n
        for k, n in rec.notes.items():
            notes[k] = notes.get(k, 0) + n
    partial = {r.name: r.partial for r in result.records if r.partial}
    excluded = {r.name: _excluded_text(r) for r in result.records
                if r.notes.get("frames_excluded_for_invalid_tip")}
    status = "failed" if result.failed else "partial" if partial else "complete"
    return StatsReport(
        source=source, kind=kind, status=status,
        videos=len(result.records) + len(result.failed) + len(result.pending),
        videos_from_cache=len(result.from_cache), videos_computed=len(result.computed),
        frames=sum(by_count.values()), tips=sum(len(r.u) for r in result.records),
        frames_by_count={str(k): by_count[k] for k in sorted(by_count)},
        frames_over_4=sum(n for k, n in by_count.items() if k > 4),
        notes=notes, failed=result.failed, bad_input=sorted(result.bad_input), partial=partial,
        excluded=excluded, pending=result.pending,
    )


def _excluded_text(rec) -> str:
    n = rec.notes
    return (f"{n['frames_excluded_for_invalid_tip']} frame(s) left out: {n.get('tips_outside_image', 0)} "
            f"tip(s) outside the {rec.width}x{rec.height} image, {n.get('tips_not_finite', 0)} at NaN/inf "
            "(a tip is in the image: check the labels and the image size / --width --height)")


def run_stats(source: str | Path, out: str | Path, kind: str = "auto", width: int | None = None,
              height: int | None = None, config: EngineConfig | None = None,
              detector_factory=None, progress: ProgressSink | None = None,
              ratio_50: Literal["percentile", "mean"] = "percentile",
              figures: bool = True, use_cache: bool = True) -> tuple[StatsReport, StatsTable | None]:
    """Compute Table I of a SOURCE and write it to ``out``.

    Writes ``table.csv``, ``table.md``, ``params.txt`` / ``params.json`` (Appendix G for
    the source's resolution), ``positions_<case>.png`` / ``distance_<case>.png``,
    ``report.json``, and the per-video cache ``out/cache/``; every file whole or not at
    all. When a video fails, the finished ones stay cached, ``report.json`` lists the
    failures and no table is written (a table of part of the data would look complete);
    the returned table is None. Outputs of an earlier run that this one does not rewrite
    are removed, so the folder never shows a table that ``report.json`` does not describe.

    Parameters
    ----------
    source, kind, width, height, detector_factory
        See :func:`scopepilot.clinical.sources.discover`.
    out : path
        Output folder (created); it must not be SOURCE or lie inside it (the next run
        would read its outputs as data), and one run at a time may use it.
    config : EngineConfig, optional
        Engine and workers; its ``cache_dir`` is set to ``out/cache`` unless ``use_cache`` is False.
    progress : ProgressSink, optional
    ratio_50 : {"percentile", "mean"}
        For the Appendix G advice.
    figures : bool
        Write the PNG figures.

    Raises
    ------
    scopepilot.outputs.OutputError
        ``out`` cannot be used (checked before any work) or is in use by another run.
    SourceError
        SOURCE cannot be read.
    RunInterrupted
        Ctrl-C / SIGTERM: ``report.json`` is written with status ``interrupted`` first.
    """
    out, source = Path(out), Path(source)
    check_output_dir(out, "--out", inputs=[source])
    units = discover(source, kind, width, height, detector_factory)
    config = (config or EngineConfig()).model_copy(
        update={"cache_dir": out / CACHE_DIRNAME if use_cache else None})
    with OutputLock(out):
        try:
            result = run_units(units, config, progress)
        except RunInterrupted as stop:
            report = summarize(str(source), units[0].kind, stop.result)
            report.status = "interrupted"
            _write_report(out, report, [])
            raise
        report = summarize(str(source), units[0].kind, result)
        table = _table(result, source, report)
        files = _write_outputs(table, report, result, source, out, ratio_50, figures) if table else []
        _write_report(out, report, files)
    return report, table


def _table(result: RunResult, source: Path, report: StatsReport) -> StatsTable | None:
    """Table I of a run without failures; None (and the reason in ``report``) otherwise."""
    if result.failed:
        return None
    table = compute_table(result.records, source=f"scopepilot stats {source}")
    if table.rows:
        return table
    why = "no tips found in any counted frame; nothing to tabulate"
    if report.excluded_tips():
        why += (f" ({report.excluded_tips()} tips were left out as outside the image or not finite: "
                "check the labels and --width/--height)")
        report.bad_input.append("<all>")
    report.failed["<all>"] = why
    report.status = "failed"
    return None


def _write_outputs(table: StatsTable, report: StatsReport, result: RunResult, source: Path,
                   out: Path, ratio_50: str, figures: bool) -> list[Path]:
    """table.csv, params.txt/json, table.md and the figures; returns the files written."""
    write_table_csv(table, out / "table.csv")
    files = [out / "table.csv"]
    if table.width and table.height:
        try:
            report.advice = recommend_parameters(table, table.width, table.height, ratio_50=ratio_50)
        except TableError as err:  # the statistics stand; only the advice cannot be given
            report.no_advice = str(err)
    if report.advice is not None:
        atomic_write_text(out / "params.txt", advice_text(report.advice) + "\n")
        atomic_write_text(out / "params.json", report.advice.model_dump_json(indent=2) + "\n")
        files += [out / "params.txt", out / "params.json"]
    atomic_write_text(out / "table.md", _markdown(table, report, source))
    files.append(out / "table.md")
    if figures:
        files += write_case_figures(pool(result.records), out)
    return files


def _markdown(table: StatsTable, report: StatsReport, source: Path) -> str:
    """table.md: the counts, the method, the warnings, the table and the Appendix G advice."""
    md = [f"# Tip distances from the image centre: {source}", "",
          f"{report.videos} video(s), {report.frames} counted frames, {report.tips} tips; "
          f"image {table.width}x{table.height} px" if table.width else "mixed image sizes",
          "",
          f"Percentiles: numpy `{PERCENTILE_METHOD}` method. Ratio = distance / half "
          "diagonal sqrt(u0^2 + v0^2). Case k = frames with exactly k tips.", ""]
    warnings = warning_lines(report)
    if warnings:
        md += ["## Warnings", "", *(f"- {w}" for w in warnings), ""]
    md.append(table_markdown(table))
    if report.advice is not None:
        md += ["## Appendix G", "", "```", advice_text(report.advice), "```", ""]
    return "\n".join(md)


def warning_lines(report: StatsReport) -> list[str]:
    """What a reader of the table must know: videos counted in part, frames left out."""
    return [f"{name}: {why}" for part in (report.partial, report.excluded) for name, why in part.items()]


def _write_report(out: Path, report: StatsReport, files: list[Path]) -> None:
    """report.json last, after removing what an earlier run wrote and this one did not."""
    report.files = [str(f) for f in files]
    _remove_stale(out, {f.resolve() for f in files})
    atomic_write_text(out / REPORT_NAME, report.model_dump_json(indent=2) + "\n")


def _remove_stale(out: Path, keep: set[Path]) -> None:
    """Delete the files the previous report.json lists, unless this run rewrote them.

    Only files directly in ``out`` (where every output goes) that the previous run wrote are
    touched: a table.csv of an earlier, complete run next to a failed run's report would look
    like this run's result.
    """
    with contextlib.suppress(OSError, ValueError, TypeError, AttributeError):
        previous = json.loads((out / REPORT_NAME).read_text(encoding="utf-8")).get("files", [])
        for name in previous:
            path = out / Path(str(name)).name  # by name: the earlier run may have had another cwd
            if path.resolve() not in keep and path.name != REPORT_NAME and path.is_file():
                path.unlink()


__all__ = ["CACHE_DIRNAME", "StatsReport", "run_stats", "summarize", "warning_lines"]
