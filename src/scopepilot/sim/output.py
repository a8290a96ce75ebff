"""Writes what a run produced into its folder: metrics, time series, figures, a one-page report."""

from __future__ import annotations

import html
import json
import math
from pathlib import Path

from scopepilot.sim import figures
from scopepilot.sim.loop import SimulationResult
from scopepilot.sim.timeseries import columns, write_csv

FIGURES = ("pixel_distance.png", "image_paths.png", "lens_path_3d.png", "joints.png")


def _json_safe(value):
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {k: _json_safe(v) for k, v in value.items()}
    if isinstance(value, list):
        return [_json_safe(v) for v in value]
    return value


def write_run(result: SimulationResult, out: Path, with_figures: bool = True) -> dict[str, Path]:
    """Write ``metrics.json``, ``timeseries.csv``, the PNG figures and ``report.html`` into ``out``.

    Also called for a run that failed half-way: what was computed is written all the same.
    """
    out.mkdir(parents=True, exist_ok=True)
    sc = result.scenario
    ts = result.timeseries
    names = [inst.name for inst in sc.instruments]
    paths: dict[str, Path] = {}
    paths["metrics"] = out / "metrics.json"
    paths["metrics"].write_text(json.dumps(_json_safe(result.metrics), indent=2) + "\n")
    paths["timeseries"] = out / "timeseries.csv"
    write_csv(paths["timeseries"], columns(ts, names))
    (out / "scenario.json").write_text(sc.model_dump_json(indent=2) + "\n")
    if with_figures and len(ts["t"]):
        prof = sc.controller.tracking.profile
        title = f"{sc.name} on {result.robot.name}"
        cam = sc.camera.pinhole()
        paths["pixel_distance"] = figures.pixel_distance(ts, names, prof.r_px, prof.R_px, title,
                                                         out / "pixel_distance.png")
        paths["image_paths"] = figures.image_paths(ts, names, cam, prof.r_px, prof.R_px, title,
                                                   out / "image_paths.png")
        paths["lens_path_3d"] = figures.lens_path_3d(ts, names, sc.rcm, title, out / "lens_path_3d.png")
        paths["joints"] = figures.joints(ts, result.robot, title, out / "joints.png")
    paths["report"] = out / "report.html"
    paths["report"].write_text(_report_html(result, [p.name for k, p in paths.items() if p.suffix == ".png"]))
    return paths


def _report_html(result: SimulationResult, pngs: list[str]) -> str:
    m = result.metrics
    rows = "".join(
        f"<tr><th>{html.escape(k)}</th><td>{html.escape(f'{v:.6g}' if isinstance(v, float) else str(v))}</td></tr>"
        for k, v in m.items() if k != "warnings"
    )
    warn = "".join(f"<li>{html.escape(w)}</li>" for w in result.warnings) or "<li>none</li>"
    imgs = "".join(f'<figure><img src="{p}" style="max-width:100%"><figcaption>{p}</figcaption></figure>'
                   for p in pngs)
    sc = result.scenario
    err = f"<p style='color:#b00'><b>Run failed:</b> {html.escape(result.error)}</p>" if result.error else ""
    return f"""<!doctype html><html><head><meta charset="utf-8"><title>scopepilot {html.escape(sc.name)}</title>
<style>body{{font-family:sans-serif;max-width:1100px;margin:auto}}table{{border-collapse:collapse}}
th,td{{border:1px solid #ccc;padding:2px 8px;text-align:left}}</style></head><body>
<h1>scopepilot: scenario {html.escape(sc.name)} on {html.escape(result.robot.name)}</h1>
<p>{html.escape(sc.description)}<br><small>source: {html.escape(sc.source)}</small></p>{err}
<h2>Metrics</h2><table>{rows}</table><h2>Warnings</h2><ul>{warn}</ul>
<h2>Figures</h2>{imgs}<p>Time series: <a href="timeseries.csv">timeseries.csv</a>,
metrics: <a href="metrics.json">metrics.json</a>.</p></body></html>
"""
