"""The demo (``make demo``): one scenario run twice, on geometric truth and through the rendered view.

1. **geometric truth** — :class:`~scopepilot.sim.loop.ClosedLoopSimulator`: the controller
   sees the projections of the true tips;
2. **vision** — :class:`~scopepilot.sim.vision_loop.VisionLoopSimulator`: MuJoCo renders the
   endoscope view at the camera rate, the shipped detector and Algorithm B find the tips,
   and only those reach the same controller on the same simulated arm.

Each run writes its own folder (``geometric/``, ``vision/``: metrics, time series, figures,
report; the vision run also ``endoscope.mp4`` and ``endoscope.webm``, the annotated view),
and ``report.html`` puts them on one page: the video, a metrics table with the two runs
side by side, and their figures.
"""

from __future__ import annotations

import html
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

from scopepilot.outputs import atomic_write_text
from scopepilot.sim.loop import ClosedLoopSimulator, SimulationResult
from scopepilot.sim.output import FIGURES, RUN_FILES, RunVideos, clear_outputs, write_run
from scopepilot.sim.scenario import Scenario

#: metrics shown side by side: (key, label, format)
SHARED_METRICS = (
    ("pixel_error_mean_px", "mean distance of the tips from the image centre (px)", "{:.1f}"),
    ("pixel_error_p98_px", "98th percentile of that distance (px)", "{:.1f}"),
    ("inside_R_fraction", "share of time every tip is inside R", "{:.3f}"),
    ("in_view_fraction", "share of time every tip is in the image", "{:.3f}"),
    ("image_shake", "image shake (rad/s)", "{:.4f}"),
    ("camera_path_m", "lens path (m)", "{:.4f}"),
    ("rcm_error_max_m", "largest RCM error (m)", "{:.1e}"),
    ("joint_limit_violations", "joint-limit violations", "{}"),
    ("unreachable_steps", "unreachable steps", "{}"),
    ("realtime_factor", "real-time factor (simulated s per wall s)", "{:.2f}"),
)
VISION_METRICS = (
    ("detection_recall", "detection recall (visible tips found)", "{:.3f}"),
    ("barycenter_error_median_px", "median Algorithm B error to the rendered jaws' centroid (px)", "{:.2f}"),
    ("tip_error_median_px", "median distance to the projected 3-D tip (px)", "{:.2f}"),
    ("held_fraction", "share of time held still (nothing detected)", "{:.3f}"),
    ("perception_latency_ms", "perception latency (ms)", "{:.0f}"),
    ("perception_compute_ms_median", "detector + Algorithm B per frame (ms)", "{:.1f}"),
    ("render_ms_median", "render per frame (ms)", "{:.1f}"),
    ("frames_rendered", "frames rendered", "{}"),
)


@dataclass(frozen=True)
class DemoResult:
    """The two runs and what was written. ``vision`` and ``report`` are None when an interrupt
    stopped the geometric run (the vision run then never started)."""

    geometric: SimulationResult
    vision: SimulationResult | None
    report: Path | None
    videos: list[Path]

    @property
    def runs(self) -> list[tuple[str, SimulationResult]]:
        return [(name, r) for name, r in (("geometric", self.geometric), ("vision", self.vision)) if r is not None]

    @property
    def interrupted(self) -> bool:
        return any(r.metrics.get("status") == "interrupted" for _, r in self.runs)

    @property
    def failed(self) -> bool:
        return any(r.metrics.get("status") == "failed" for _, r in self.runs)


#: what the demo writes at the top of its folder; each run folder holds :data:`~scopepilot.sim.output.RUN_FILES`
DEMO_FILES = ("report.html",)


def clear_demo(out: Path) -> None:
    """Remove what an earlier demo wrote into ``out`` (its page and both run folders' files), nothing else."""
    clear_outputs(out, DEMO_FILES)
    for name in ("geometric", "vision"):
        if (out / name).is_dir():
            clear_outputs(out / name, RUN_FILES)


def run_demo(scenario: Scenario, out: str | Path, robot: str | None = None, model: str | Path | None = None,
             camera_rate: float = 30.0, latency: float = 0.05, hold: float = 0.3,
             progress: Callable[[str, int, int], None] | None = None) -> DemoResult:
    """Run ``scenario`` on geometric truth and through the rendered view; write both and the page.

    What an earlier demo wrote into ``out`` is removed first (:func:`clear_demo`). An
    interrupt (Ctrl-C, or SIGTERM under :func:`scopepilot.outputs.sigterm_as_interrupt`)
    stops the run it hits; what was computed is written, marked ``interrupted``, and a stop
    during the geometric run skips the vision run and the page.

    Parameters
    ----------
    model : path, optional
        ONNX detector; the shipped model when omitted.
    camera_rate, latency, hold : float
        Frames per second, perception latency (s) and how long a missed tip is held (s).
    progress : callable, optional
        ``progress(run_name, done_steps, total_steps)``.

    Raises
    ------
    ValueError, RuntimeError
        For a bad vision configuration or a model that cannot be loaded (before anything runs).
    """
    from scopepilot.sim.vision_loop import VisionLoopConfig, VisionLoopSimulator, make_perception
    from scopepilot.vision.tip_tracks import TipTrackConfig

    out = Path(out)
    geo_sim = ClosedLoopSimulator(scenario, robot=robot)
    vis_sim = VisionLoopSimulator(scenario, make_perception("detector", model), robot=robot,
                                  config=VisionLoopConfig(camera_rate=camera_rate, latency=latency,
                                                          tracks=TipTrackConfig(hold_s=hold)))
    prof = vis_sim.params.tracking.profile
    videos = RunVideos(out / "vision", vis_sim.camera, prof.r_px, prof.R_px, camera_rate)
    vis_sim.frame_hook = videos.recorder

    def report(name):
        return None if progress is None else (lambda done, total: progress(name, done, total))

    clear_demo(out)
    geometric = geo_sim.run(progress=report("geometric"))
    write_run(geometric, out / "geometric")
    if geometric.metrics.get("status") == "interrupted":
        return DemoResult(geometric, None, None, [])
    try:
        vision = vis_sim.run(progress=report("vision"))
    finally:
        written = videos.close()
    write_run(vision, out / "vision")
    page = out / "report.html"
    atomic_write_text(page, demo_html(geometric, vision, video="vision/endoscope.webm" if written else None,
                                      video_mp4="vision/endoscope.mp4", figures=_figures_of(out)))
    return DemoResult(geometric, vision, page, written)


def _figures_of(out: Path) -> list[str]:
    """The figure names both runs wrote (a run stopped before its first step has none)."""
    return [name for name in FIGURES if (out / "geometric" / name).exists() and (out / "vision" / name).exists()]


def _fmt(value, fmt: str) -> str:
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return "—"
    return fmt.format(value)


def _status_html(name: str, result: SimulationResult) -> str:
    status = result.metrics.get("status", "ok")
    if status == "ok":
        return ""
    what = "interrupted" if status == "interrupted" else "failed"
    return (f"<p style='color:#b00'><b>{name} run {what}:</b> {html.escape(str(result.error))} "
            f"({result.metrics.get('steps', 0)} steps computed)</p>")


def _video_html(video: str | None, video_mp4: str) -> str:
    if video is None:
        return "<p>No frame was rendered.</p>"
    return f"""<video src="{html.escape(video)}" controls loop muted autoplay style="max-width:100%"></video>
<p><small>Grey circle: r; orange: R; cyan boxes: detections; green crosses: Algorithm B tips; white rings:
true tips; yellow dot: tracking point; magenta arrow: the lateral command. Also as
<a href="{html.escape(video_mp4)}">MP4</a>.</small></p>"""


def demo_html(geometric: SimulationResult, vision: SimulationResult, video: str | None, video_mp4: str,
              figures: tuple[str, ...] | list[str] = FIGURES) -> str:
    """The one-page report: video, metrics of both runs side by side, figures (paths relative to the page).

    ``video`` is None when no frame was rendered; ``figures`` are the figure names both runs wrote.
    """
    g, v = geometric.metrics, vision.metrics
    sc = vision.scenario
    rows = "".join(f"<tr><th>{html.escape(label)}</th><td>{_fmt(g.get(k), f)}</td><td>{_fmt(v.get(k), f)}</td></tr>"
                   for k, label, f in SHARED_METRICS)
    rows += "".join(f"<tr><th>{html.escape(label)}</th><td>—</td><td>{_fmt(v.get(k), f)}</td></tr>"
                    for k, label, f in VISION_METRICS)
    errors = "".join(_status_html(name, r) for name, r in (("geometric", geometric), ("vision", vision)))
    warnings = [f"{name}: {w}" for name, r in (("geometric", geometric), ("vision", vision)) for w in r.warnings]
    warn = "".join(f"<li>{html.escape(w)}</li>" for w in warnings) or "<li>none</li>"
    figs = "".join(
        f"<tr><td><img src='geometric/{name}'></td><td><img src='vision/{name}'></td></tr>" for name in figures)
    return f"""<!doctype html><html><head><meta charset="utf-8"><title>scopepilot demo: {html.escape(sc.name)}</title>
<style>body{{font-family:sans-serif;max-width:1300px;margin:auto}}table{{border-collapse:collapse}}
th,td{{border:1px solid #ccc;padding:2px 8px;text-align:left;vertical-align:top}}img{{max-width:100%}}
.figs td{{width:50%}}</style></head><body>
<h1>scopepilot demo: scenario {html.escape(sc.name)} on the simulated {html.escape(vision.robot.name)}</h1>
<p>{html.escape(sc.description)}<br><small>source: {html.escape(sc.source)}</small></p>
<p>The same controller ({html.escape(str(v.get("controller")))}) on the same arm, twice: on <b>geometric
truth</b> (the projections of the true tips) and through <b>vision</b>: the MuJoCo endoscope view rendered
at {_fmt(v.get("camera_rate_hz"), "{:.0f}")} Hz, the shipped detector and Algorithm B, with
{_fmt(v.get("perception_latency_ms"), "{:.0f}")} ms of latency; when nothing is detected tracking
stops while the depth band and the safety layer still act. Tracking metrics use the true tips in both runs.</p>{errors}
<h2>The endoscope view (vision run)</h2>
{_video_html(video, video_mp4)}
<h2>Metrics</h2><table><tr><th></th><th>geometric truth</th><th>vision</th></tr>{rows}</table>
<h2>Warnings</h2><ul>{warn}</ul>
<h2>Figures</h2><table class="figs"><tr><th>geometric truth</th><th>vision</th></tr>{figs}</table>
<p>Each run's own report, metrics and time series: <a href="geometric/report.html">geometric/</a>,
<a href="vision/report.html">vision/</a>.</p></body></html>
"""
