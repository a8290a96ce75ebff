"""Writes what a run produced into its folder: metrics, time series, figures, a one-page report.

A run folder is complete when its ``metrics.json`` says so:

- every file is written whole or not at all (a temporary file beside it, renamed into
  place), so a failure half-way never leaves a CSV cut mid-row;
- ``metrics.json`` is written last; its ``status`` is ``ok``, ``interrupted`` (Ctrl-C or
  SIGTERM: the steps done before it) or ``failed`` (with ``error``), and a file that could
  not be written turns it into ``failed``, naming the file and the cause;
- before a run, :func:`clear_outputs` removes what an earlier scopepilot run wrote into the
  folder (the names in :data:`RUN_FILES` and leftover temporaries), so a reused ``--out``
  never mixes the figures or video of an older run with this one. Other files are left alone.
"""

from __future__ import annotations

import html
import json
import math
import os
from pathlib import Path
from typing import Callable, Iterable

from scopepilot.outputs import atomic_write_text, partial_path
from scopepilot.sim import figures
from scopepilot.sim.loop import SimulationResult
from scopepilot.sim.timeseries import columns, write_csv

FIGURES = ("pixel_distance.png", "image_paths.png", "lens_path_3d.png", "joints.png")
#: the annotated endoscope view of a vision run
VIDEOS = ("endoscope.mp4", "endoscope.webm")
#: every file a run writes into its folder: what :func:`clear_outputs` removes before the next run
RUN_FILES = ("metrics.json", "timeseries.csv", "scenario.json", "report.html") + FIGURES + VIDEOS


def clear_outputs(folder: Path, names: Iterable[str]) -> list[Path]:
    """Remove the files ``names`` and their leftover temporaries from ``folder``; return what was removed.

    Only these names are touched (what scopepilot itself writes), never another file.
    """
    folder = Path(folder)
    removed = []
    for name in names:
        # atomic_path's temporaries (.NAME.xxxx.part) and the videos' (.STEM.partial.SUFFIX), left by a killed run
        for path in [folder / name, *folder.glob(f".{name}.*.part"), partial_path(folder / name)]:
            if path.is_file() or path.is_symlink():
                path.unlink()
                removed.append(path)
    return removed


def _json_safe(value):
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {k: _json_safe(v) for k, v in value.items()}
    if isinstance(value, list):
        return [_json_safe(v) for v in value]
    return value


def mark_failed(result: SimulationResult, problems: list[str]) -> None:
    """Record write failures in ``result``: status ``failed``, ``error`` naming them after any run error."""
    if not problems:
        return
    text = "; ".join(problems)
    result.error = f"{result.error}; {text}" if result.error else text
    result.metrics["status"] = "failed"
    result.metrics["error"] = result.error


def _attempt(paths: dict[str, Path], problems: list[str], key: str, path: Path,
             write: Callable[[Path], object]) -> None:
    """Write one file; a failure is collected (the other files are still written), never raised."""
    try:
        write(path)
    except Exception as exc:  # disk full, a folder made read-only mid-run, a figure that cannot be drawn
        problems.append(f"writing {path.name}: {type(exc).__name__}: {exc}")
    else:
        paths[key] = path


def _write_figures(result: SimulationResult, out: Path, paths: dict, problems: list) -> None:
    sc, ts = result.scenario, result.timeseries
    names = [inst.name for inst in sc.instruments]
    prof = sc.controller.tracking.profile
    title = f"{sc.name} on {result.robot.name}"
    cam = sc.camera.pinhole()
    draw = {
        "pixel_distance": lambda p: figures.pixel_distance(ts, names, prof.r_px, prof.R_px, title, p),
        "image_paths": lambda p: figures.image_paths(ts, names, cam, prof.r_px, prof.R_px, title, p),
        "lens_path_3d": lambda p: figures.lens_path_3d(ts, names, sc.rcm, title, p),
        "joints": lambda p: figures.joints(ts, result.robot, title, p),
    }
    for key, fn in draw.items():
        _attempt(paths, problems, key, out / f"{key}.png", fn)


def write_run(result: SimulationResult, out: Path, with_figures: bool = True) -> dict[str, Path]:
    """Write ``timeseries.csv``, ``scenario.json``, the PNG figures, ``report.html`` and, last, ``metrics.json``.

    Also called for a run that failed or was interrupted half-way: what was computed is
    written all the same. A file that cannot be written is left out (no half file) and
    recorded: ``result.error``, ``result.metrics["status"] = "failed"`` and so in
    ``metrics.json``.

    Returns
    -------
    dict
        The paths written, by key (``metrics``, ``timeseries``, ``scenario``, the figure
        names, ``report``).

    Raises
    ------
    OSError
        When ``metrics.json`` itself cannot be written (the folder then has no metrics.json).
    """
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    sc, ts = result.scenario, result.timeseries
    names = [inst.name for inst in sc.instruments]
    paths: dict[str, Path] = {}
    problems: list[str] = []
    _attempt(paths, problems, "timeseries", out / "timeseries.csv", lambda p: write_csv(p, columns(ts, names)))
    _attempt(paths, problems, "scenario", out / "scenario.json",
             lambda p: atomic_write_text(p, sc.model_dump_json(indent=2) + "\n"))
    if with_figures and len(ts["t"]):
        _write_figures(result, out, paths, problems)
    mark_failed(result, problems)
    report_problems: list[str] = []
    _attempt(paths, report_problems, "report", out / "report.html",
             lambda p: atomic_write_text(p, _report_html(result, paths)))
    mark_failed(result, report_problems)
    atomic_write_text(out / "metrics.json", json.dumps(_json_safe(result.metrics), indent=2) + "\n")
    paths["metrics"] = out / "metrics.json"
    return paths


def _status_html(result: SimulationResult) -> str:
    status = result.metrics.get("status", "ok")
    if status == "ok":
        return ""
    what = "Run interrupted" if status == "interrupted" else "Run failed"
    return (f"<p style='color:#b00'><b>{what}:</b> {html.escape(str(result.error))}. "
            f"The results below cover the {result.metrics.get('steps', 0)} steps computed.</p>")


def _report_html(result: SimulationResult, written: dict[str, Path]) -> str:
    """The run's page; it links only the files that were written."""
    m = result.metrics
    rows = "".join(
        f"<tr><th>{html.escape(k)}</th><td>{html.escape(f'{v:.6g}' if isinstance(v, float) else str(v))}</td></tr>"
        for k, v in m.items() if k != "warnings"
    )
    warn = "".join(f"<li>{html.escape(w)}</li>" for w in result.warnings) or "<li>none</li>"
    pngs = [p.name for p in written.values() if p.suffix == ".png"]
    imgs = "".join(f'<figure><img src="{html.escape(p)}" style="max-width:100%"><figcaption>{html.escape(p)}'
                   "</figcaption></figure>" for p in pngs) or "<p>none written</p>"
    data = [f'<a href="timeseries.csv">timeseries.csv</a>'] if "timeseries" in written else []
    data.append('<a href="metrics.json">metrics.json</a>')
    sc = result.scenario
    return f"""<!doctype html><html><head><meta charset="utf-8"><title>scopepilot {html.escape(sc.name)}</title>
<style>body{{font-family:sans-serif;max-width:1100px;margin:auto}}table{{border-collapse:collapse}}
th,td{{border:1px solid #ccc;padding:2px 8px;text-align:left}}</style></head><body>
<h1>scopepilot: scenario {html.escape(sc.name)} on {html.escape(result.robot.name)}</h1>
<p>{html.escape(sc.description)}<br><small>source: {html.escape(sc.source)}</small></p>{_status_html(result)}
<h2>Metrics</h2><table>{rows}</table><h2>Warnings</h2><ul>{warn}</ul>
<h2>Figures</h2>{imgs}<p>Data: {", ".join(data)}.</p></body></html>
"""


class RunVideos:
    """The annotated endoscope videos of a vision run (:data:`VIDEOS`), recorded under temporary names.

    They are renamed into place by :meth:`close`, once the encoder has finished them, so a
    video is never seen as complete while it is still being written (or after a crash). An
    interrupted run's video holds the frames rendered until then.

    Parameters
    ----------
    folder : Path
        The run folder.
    camera : PinholeCamera
    r_px, R_px : float
        The space-vector law's circles drawn on the view (px).
    fps : float
        The camera rate (Hz).
    """

    def __init__(self, folder: Path, camera, r_px: float, R_px: float, fps: float) -> None:
        from scopepilot.render.annotate import EndoscopeRecorder

        self.final = [Path(folder) / name for name in VIDEOS]
        # keep the suffix last: the video writer picks the codec from it
        temps = [partial_path(p) for p in self.final]
        self.recorder = EndoscopeRecorder(camera, r_px, R_px, temps, fps)

    def close(self) -> list[Path]:
        """Finish the videos and move them into place; return the videos written (none if no frame)."""
        self.recorder.close()
        done = []
        for tmp, final in zip(self.recorder.paths, self.final):
            if tmp.exists():
                os.replace(tmp, final)
                done.append(final)
        return done
