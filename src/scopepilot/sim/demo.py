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

from scopepilot.sim.loop import ClosedLoopSimulator, SimulationResult
from scopepilot.sim.output import write_run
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
    geometric: SimulationResult
    vision: SimulationResult
    report: Path
    videos: list[Path]

    @property
    def failed(self) -> bool:
        return bool(self.geometric.error or self.vision.error)


def run_demo(scenario: Scenario, out: str | Path, robot: str | None = None, model: str | Path | None = None,
             camera_rate: float = 30.0, latency: float = 0.05, hold: float = 0.3,
             progress: Callable[[str, int, int], None] | None = None) -> DemoResult:
    """Run ``scenario`` on geometric truth and through the rendered view; write both and the page.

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
    from scopepilot.render.annotate import EndoscopeRecorder
    from scopepilot.sim.vision_loop import VisionLoopConfig, VisionLoopSimulator, make_perception
    from scopepilot.vision.tip_tracks import TipTrackConfig

    out = Path(out)
    geo_sim = ClosedLoopSimulator(scenario, robot=robot)
    vis_sim = VisionLoopSimulator(scenario, make_perception("detector", model), robot=robot,
                                  config=VisionLoopConfig(camera_rate=camera_rate, latency=latency,
                                                          tracks=TipTrackConfig(hold_s=hold)))
    prof = vis_sim.params.tracking.profile
    recorder = EndoscopeRecorder(vis_sim.camera, prof.r_px, prof.R_px,
                                 [out / "vision" / "endoscope.mp4", out / "vision" / "endoscope.webm"], camera_rate)
    vis_sim.frame_hook = recorder

    def report(name):
        return None if progress is None else (lambda done, total: progress(name, done, total))

    geometric = geo_sim.run(progress=report("geometric"))
    write_run(geometric, out / "geometric")
    try:
        vision = vis_sim.run(progress=report("vision"))
    finally:
        recorder.close()
    write_run(vision, out / "vision")
    page = out / "report.html"
    page.write_text(demo_html(geometric, vision, video="vision/endoscope.webm", video_mp4="vision/endoscope.mp4"))
    return DemoResult(geometric, vision, page, recorder.paths)


def _fmt(value, fmt: str) -> str:
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return "—"
    return fmt.format(value)


def demo_html(geometric: SimulationResult, vision: SimulationResult, video: str, video_mp4: str) -> str:
    """The one-page report: video, metrics of both runs side by side, figures (paths relative to the page)."""
    g, v = geometric.metrics, vision.metrics
    sc = vision.scenario
    rows = "".join(f"<tr><th>{html.escape(label)}</th><td>{_fmt(g.get(k), f)}</td><td>{_fmt(v.get(k), f)}</td></tr>"
                   for k, label, f in SHARED_METRICS)
    rows += "".join(f"<tr><th>{html.escape(label)}</th><td>—</td><td>{_fmt(v.get(k), f)}</td></tr>"
                    for k, label, f in VISION_METRICS)
    errors = "".join(f"<p style='color:#b00'><b>{name} run failed:</b> {html.escape(r.error)}</p>"
                     for name, r in (("geometric", geometric), ("vision", vision)) if r.error)
    warnings = [f"{name}: {w}" for name, r in (("geometric", geometric), ("vision", vision)) for w in r.warnings]
    warn = "".join(f"<li>{html.escape(w)}</li>" for w in warnings) or "<li>none</li>"
    figs = "".join(
        f"<tr><td><img src='geometric/{name}'></td><td><img src='vision/{name}'></td></tr>"
        for name in ("pixel_distance.png", "image_paths.png", "lens_path_3d.png", "joints.png"))
    return f"""<!doctype html><html><head><meta charset="utf-8"><title>scopepilot demo: {html.escape(sc.name)}</title>
<style>body{{font-family:sans-serif;max-width:1300px;margin:auto}}table{{border-collapse:collapse}}
th,td{{border:1px solid #ccc;padding:2px 8px;text-align:left;vertical-align:top}}img{{max-width:100%}}
.figs td{{width:50%}}</style></head><body>
<h1>scopepilot demo: scenario {html.escape(sc.name)} on the simulated {html.escape(vision.robot.name)}</h1>
<p>{html.escape(sc.description)}<br><small>source: {html.escape(sc.source)}</small></p>
<p>The same controller ({html.escape(str(v.get("controller")))}) on the same arm, twice: on <b>geometric
truth</b> (the projections of the true tips) and through <b>vision</b>: the MuJoCo endoscope view rendered
at {_fmt(v.get("camera_rate_hz"), "{:.0f}")} Hz, the shipped detector and Algorithm B, with
{_fmt(v.get("perception_latency_ms"), "{:.0f}")} ms of latency; the lens holds still when nothing is
detected. Tracking metrics use the true tips in both runs.</p>{errors}
<h2>The endoscope view (vision run)</h2>
<video src="{html.escape(video)}" controls loop muted autoplay style="max-width:100%"></video>
<p><small>Grey circle: r; orange: R; cyan boxes: detections; green crosses: Algorithm B tips; white rings:
true tips; yellow dot: tracking point; magenta arrow: the lateral command. Also as
<a href="{html.escape(video_mp4)}">MP4</a>.</small></p>
<h2>Metrics</h2><table><tr><th></th><th>geometric truth</th><th>vision</th></tr>{rows}</table>
<h2>Warnings</h2><ul>{warn}</ul>
<h2>Figures</h2><table class="figs"><tr><th>geometric truth</th><th>vision</th></tr>{figs}</table>
<p>Each run's own report, metrics and time series: <a href="geometric/report.html">geometric/</a>,
<a href="vision/report.html">vision/</a>.</p></body></html>
"""
