"""``scopepilot demo``: a scenario on geometric truth and through the rendered view, on one page."""

from __future__ import annotations

from pathlib import Path
from typing import Optional

import typer
from rich.console import Console
from rich.markup import escape
from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn, TimeRemainingColumn

from scopepilot.cli.app import app
from scopepilot.cli.errors import fail
from scopepilot.cli.simulate import EXIT_INTERRUPTED, check_out, locked, vision_config, with_timing

console = Console(stderr=True, soft_wrap=True)  # a message is one line, never wrapped mid-path


@app.command(help="""The whole system on the simulated arm, with and without vision (what `make demo` runs).

Runs --scenario twice with the same controller and robot: once on geometric truth (the
controller sees the projections of the true tips) and once through the rendered endoscope
view (MuJoCo, headless): image -> detector (--model, default the shipped one) ->
Algorithm B -> tracking point -> control -> robot -> next image. Writes into --out:
geometric/ and vision/ (each: metrics.json, timeseries.csv, figures, report.html),
vision/endoscope.mp4 and vision/endoscope.webm (the annotated endoscope view), and
report.html: the video, both runs' metrics side by side and their figures. Prints the
report's path. Needs the 'render' extra (mujoco).

--out is checked before the runs and locked while they run; what an earlier demo wrote
there is removed first, other files are kept. Ctrl-C or SIGTERM writes what was computed,
marked "interrupted" in metrics.json, and exits 130 (a stop during the geometric run skips
the vision run and the page); a failed run exits 1.""")
def demo(
    scenario: str = typer.Option("IV-D", "--scenario", "-s", help="Built-in scenario: F2, IV-A, IV-B, IV-C, IV-D, IV-E."),
    scenario_file: Optional[Path] = typer.Option(None, "--scenario-file", "-f", help="Your own scenario YAML."),
    robot: Optional[str] = typer.Option("ur3", "--robot", "-r", help="ur3 or mycobot_pro600."),
    model: Optional[Path] = typer.Option(None, help="ONNX detector; default: the shipped model."),
    duration: Optional[float] = typer.Option(None, help="Override the scenario's duration (s), at most 3600."),
    camera_rate: float = typer.Option(30.0, help="Frames per second of the rendered camera."),
    latency: float = typer.Option(0.05, help="Perception latency (s)."),
    hold: float = typer.Option(0.3, help="How long a tip the detector misses is held, moving with the tips "
                                         "still seen (s); 0 = each frame's detections only."),
    out: Path = typer.Option(Path("runs/demo"), "--out", "-o", help="Output folder."),
) -> None:
    from scopepilot.sim.scenario import ScenarioError, builtin_scenario, load_scenario

    try:
        sc = load_scenario(scenario_file) if scenario_file is not None else builtin_scenario(scenario)
    except ScenarioError as err:
        fail(str(err))
    where = f"{scenario_file}: duration" if scenario_file is not None else "duration"
    [sc] = with_timing([sc], duration, None, where)
    vision_config(camera_rate, latency, hold)  # refused here, naming the option, not inside the run
    check_out([out, out / "geometric", out / "vision"], [p for p in (scenario_file, model) if p is not None])
    try:
        from scopepilot.sim.demo import run_demo
    except ImportError as err:
        fail(f"{err}; the demo renders with MuJoCo: pip install 'scopepilot[render]'")
    try:
        with locked([out, out / "geometric", out / "vision"], ()):  # run_demo clears the earlier demo's files
            res = _run(run_demo, sc, out, robot, model, camera_rate, latency, hold)
    except KeyboardInterrupt:  # while writing: each file is whole or absent
        fail(f"interrupted while writing the results into {out}", code=EXIT_INTERRUPTED)
    _summary(res, out)
    if res.interrupted:
        raise typer.Exit(code=EXIT_INTERRUPTED)
    if res.failed:
        raise typer.Exit(code=1)


def _run(run_demo, sc, out, robot, model, camera_rate, latency, hold):
    """Both runs with a progress display; :func:`fail` when the vision run cannot start or a write fails."""
    with Progress(TextColumn("{task.description}"), BarColumn(), TextColumn("{task.completed}/{task.total} steps"),
                  TimeElapsedColumn(), TimeRemainingColumn(), console=console) as progress:
        tasks = {name: progress.add_task(escape(f"{sc.name} {name}"), total=None) for name in ("geometric", "vision")}
        try:
            return run_demo(sc, out, robot=robot, model=model, camera_rate=camera_rate, latency=latency, hold=hold,
                            progress=lambda name, done, total: progress.update(tasks[name], completed=done,
                                                                               total=total))
        except (ValueError, RuntimeError, ImportError) as err:  # a model or renderer that cannot start
            progress.stop()
            fail(str(err))
        except OSError as err:  # a result file that cannot be written
            progress.stop()
            fail(f"--out: cannot write into {out}: {err}", code=1)


def _summary(res, out: Path) -> None:
    """Both runs' key numbers, warnings, failures and the paths written."""
    g = res.geometric.metrics
    line = f"geometric truth: inside R {g['inside_R_fraction']:.3f}, mean {g['pixel_error_mean_px']:.1f} px"
    if res.vision is not None:
        v = res.vision.metrics
        line += (f" | vision: inside R {v['inside_R_fraction']:.3f}, mean {v['pixel_error_mean_px']:.1f} px, "
                 f"recall {v['detection_recall']:.2f}, Algorithm B error {v['barycenter_error_median_px']:.1f} px, "
                 f"x{v['realtime_factor']:.2f} real time")
    console.print(escape(line))
    for name, r in res.runs:
        for w in r.warnings:
            console.print(f"[yellow]warning[/yellow] {escape(f'{name}: {w}')}")
        status = r.metrics.get("status")
        if status in ("failed", "interrupted"):
            what = "[red]run failed[/red]" if status == "failed" else "[yellow]interrupted[/yellow]"
            console.print(f"{what} {escape(f'{name}: {r.error} (partial results in {out / name})')}")
    if res.vision is None:
        console.print("[yellow]interrupted[/yellow] before the vision run; no report page written")
    for path in res.videos:
        print(f"video: {path}")
    if res.report is not None:
        print(f"report: {res.report}")
