"""``scopepilot demo``: a scenario on geometric truth and through the rendered view, on one page."""

from __future__ import annotations

from pathlib import Path
from typing import Optional

import typer
from rich.console import Console
from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn, TimeRemainingColumn

from scopepilot.cli.app import app

console = Console(stderr=True)


@app.command(help="""The whole system on the simulated arm, with and without vision (what `make demo` runs).

Runs --scenario twice with the same controller and robot: once on geometric truth (the
controller sees the projections of the true tips) and once through the rendered endoscope
view (MuJoCo, headless): image -> detector (--model, default the shipped one) ->
Algorithm B -> tracking point -> control -> robot -> next image. Writes into --out:
geometric/ and vision/ (each: metrics.json, timeseries.csv, figures, report.html),
vision/endoscope.mp4 and vision/endoscope.webm (the annotated endoscope view), and
report.html: the video, both runs' metrics side by side and their figures. Prints the
report's path. Needs the 'render' extra (mujoco).""")
def demo(
    scenario: str = typer.Option("IV-D", "--scenario", "-s", help="Built-in scenario: F2, IV-A, IV-B, IV-C, IV-D, IV-E."),
    scenario_file: Optional[Path] = typer.Option(None, "--scenario-file", "-f", help="Your own scenario YAML."),
    robot: Optional[str] = typer.Option("ur3", "--robot", "-r", help="ur3 or mycobot_pro600."),
    model: Optional[Path] = typer.Option(None, help="ONNX detector; default: the shipped model."),
    duration: Optional[float] = typer.Option(None, help="Override the scenario's duration (s)."),
    camera_rate: float = typer.Option(30.0, help="Frames per second of the rendered camera."),
    latency: float = typer.Option(0.05, help="Perception latency (s)."),
    hold: float = typer.Option(0.3, help="How long a tip the detector misses is held, moving with the tips "
                                         "still seen (s); 0 = each frame's detections only."),
    out: Path = typer.Option(Path("runs/demo"), "--out", "-o", help="Output folder."),
) -> None:
    from scopepilot.sim.scenario import ScenarioError, builtin_scenario, load_scenario

    try:
        sc = load_scenario(scenario_file) if scenario_file is not None else builtin_scenario(scenario)
        if duration is not None:
            sc = type(sc).model_validate({**sc.model_dump(), "duration": duration})
        from scopepilot.sim.demo import run_demo
    except (ScenarioError, ValueError) as err:
        console.print(f"[red]error:[/red] {err}")
        raise typer.Exit(code=2)
    except ImportError as err:
        console.print(f"[red]error:[/red] {err}; the demo renders with MuJoCo: pip install 'scopepilot[render]'")
        raise typer.Exit(code=2)
    with Progress(TextColumn("{task.description}"), BarColumn(), TextColumn("{task.completed}/{task.total} steps"),
                  TimeElapsedColumn(), TimeRemainingColumn(), console=console) as progress:
        tasks = {name: progress.add_task(f"{sc.name} {name}", total=None) for name in ("geometric", "vision")}
        try:
            res = run_demo(sc, out, robot=robot, model=model, camera_rate=camera_rate, latency=latency, hold=hold,
                           progress=lambda name, done, total: progress.update(tasks[name], completed=done, total=total))
        except (ValueError, RuntimeError, OSError, ImportError) as err:
            progress.console.print(f"[red]error:[/red] {err}")
            raise typer.Exit(code=2)
    g, v = res.geometric.metrics, res.vision.metrics
    console.print(f"geometric truth: inside R {g['inside_R_fraction']:.3f}, mean {g['pixel_error_mean_px']:.1f} px | "
                  f"vision: inside R {v['inside_R_fraction']:.3f}, mean {v['pixel_error_mean_px']:.1f} px, "
                  f"recall {v['detection_recall']:.2f}, Algorithm B error {v['barycenter_error_median_px']:.1f} px, "
                  f"x{v['realtime_factor']:.2f} real time")
    for name, r in (("geometric", res.geometric), ("vision", res.vision)):
        for w in r.warnings:
            console.print(f"[yellow]warning[/yellow] {name}: {w}")
        if r.error:
            console.print(f"[red]run failed[/red] {name}: {r.error} (partial results in {out / name})")
    for path in res.videos:
        print(f"video: {path}")
    print(f"report: {res.report}")
    if res.failed:
        raise typer.Exit(code=1)
