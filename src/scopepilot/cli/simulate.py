"""``scopepilot simulate``: run scenarios closed loop on a simulated arm."""

from __future__ import annotations

from pathlib import Path
from typing import Optional

import typer
from rich.console import Console
from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn, TimeRemainingColumn
from rich.table import Table

from scopepilot.cli.app import app

console = Console(stderr=True)


@app.command(help="""Run a scenario closed loop on the simulated robot and write its results.

--controller picks the control law: space-vector (seed 001), aehr (seed 000) or ibvs.
Writes into --out: metrics.json, timeseries.csv (one row per control step), PNG figures
(pixel distance vs time, tip paths in the image, lens path in 3-D, joints) and
report.html. --scenario all runs the six scenarios of seed 001 Appendix F (F2, IV-A,
IV-B, IV-C, IV-D, IV-E) into one sub-folder each.

--vision closes the loop through the rendered endoscope view (MuJoCo): the camera renders
at --camera-rate while the control loop runs at its step, perception (--perception:
the shipped detector, or 'mask', a segmentation of the render) runs on every frame with
--latency, only detected tips reach the controller (a tip the detector misses is held for
--hold seconds, moving with the tips still seen), and the lens holds still when nothing is
detected. metrics.json then adds detection_recall, tip_error_median_px and
perception_latency_ms.""")
def simulate(
    scenario: str = typer.Option("IV-D", "--scenario", "-s",
                                 help="Built-in scenario: F2, IV-A, IV-B, IV-C, IV-D, IV-E, or 'all'."),
    scenario_file: Optional[Path] = typer.Option(None, "--scenario-file", "-f",
                                                 help="Your own scenario YAML (overrides --scenario)."),
    robot: Optional[str] = typer.Option(None, "--robot", "-r",
                                        help="ur3 or mycobot_pro600 (default: the scenario's robot)."),
    controller: Optional[str] = typer.Option(
        None, "--controller", "-c",
        help="space-vector (seed 001), aehr (seed 000) or ibvs (classic baseline); default: the scenario's."),
    out: Path = typer.Option(Path("runs/sim"), "--out", "-o", help="Output folder."),
    duration: Optional[float] = typer.Option(None, help="Override the scenario's duration (s)."),
    dt: Optional[float] = typer.Option(None, help="Override the control step (s); default 0.002."),
    figures: bool = typer.Option(True, "--figures/--no-figures", help="Write the PNG figures."),
    vision: bool = typer.Option(False, "--vision", help="Close the loop through the rendered view and perception."),
    perception: str = typer.Option("detector", help="With --vision: 'detector' (shipped ONNX model) or 'mask'."),
    model: Optional[Path] = typer.Option(None, help="With --vision --perception detector: an ONNX model file."),
    camera_rate: float = typer.Option(30.0, help="With --vision: frames per second of the rendered camera."),
    latency: float = typer.Option(0.05, help="With --vision: perception latency (s)."),
    hold: float = typer.Option(0.3, help="With --vision: how long a tip the detector misses is held, moving "
                                         "with the tips still seen (s); 0 = each frame's detections only, "
                                         "as in the seed."),
    video: bool = typer.Option(True, "--video/--no-video",
                               help="With --vision: write the annotated endoscope view, endoscope.mp4 and "
                                    "endoscope.webm (for browsers)."),
) -> None:
    from scopepilot.sim.loop import ClosedLoopSimulator
    from scopepilot.sim.output import write_run
    from scopepilot.sim.scenario import BUILTIN_SCENARIOS, ScenarioError, builtin_scenario, load_scenario

    try:
        if scenario_file is not None:
            jobs = [(load_scenario(scenario_file), out)]
        elif scenario == "all":
            jobs = [(builtin_scenario(name), out / name) for name in BUILTIN_SCENARIOS]
        else:
            jobs = [(builtin_scenario(scenario), out)]
        if duration is not None or dt is not None:
            update = {k: v for k, v in (("duration", duration), ("dt", dt)) if v is not None}
            jobs = [(type(sc).model_validate({**sc.model_dump(), **update}), o) for sc, o in jobs]
        if vision:
            from scopepilot.sim.vision_loop import VisionLoopConfig, VisionLoopSimulator, make_perception

            from scopepilot.vision.tip_tracks import TipTrackConfig

            vcfg = VisionLoopConfig(camera_rate=camera_rate, latency=latency, tracks=TipTrackConfig(hold_s=hold))
            percept = make_perception(perception, model)
            sims = [(VisionLoopSimulator(sc, percept, robot=robot, controller=controller, config=vcfg), o)
                    for sc, o in jobs]
            if video:
                from scopepilot.render.annotate import EndoscopeRecorder

                for sim, o in sims:
                    prof = sim.params.tracking.profile
                    sim.frame_hook = EndoscopeRecorder(sim.camera, prof.r_px, prof.R_px,
                                                       [o / "endoscope.mp4", o / "endoscope.webm"], camera_rate)
        else:
            sims = [(ClosedLoopSimulator(sc, robot=robot, controller=controller), o) for sc, o in jobs]
    except (ScenarioError, ValueError, RuntimeError) as err:
        console.print(f"[red]error:[/red] {err}")
        raise typer.Exit(code=2)

    summary = []
    failed = False
    writers = [sim.frame_hook for sim, _ in sims if getattr(sim, "frame_hook", None) is not None]
    with Progress(TextColumn("{task.description}"), BarColumn(), TextColumn("{task.completed}/{task.total} steps"),
                  TimeElapsedColumn(), TimeRemainingColumn(), console=console) as progress:
        for sim, folder in sims:
            task = progress.add_task(f"{sim.scenario.name} / {sim.params.kind} on {sim.robot.name}", total=None)
            result = sim.run(progress=lambda done, total, task=task: progress.update(task, completed=done, total=total))
            paths = write_run(result, folder, with_figures=figures)
            for w in result.warnings:
                progress.console.print(f"[yellow]warning[/yellow] {sim.scenario.name}: {w}")
            if result.error:
                failed = True
                progress.console.print(f"[red]run failed[/red] {sim.scenario.name}: {result.error} "
                                       f"(partial results in {folder})")
            summary.append((result.metrics, paths["report"]))

    for hook in writers:
        hook.close()
        for path in hook.paths:
            print(f"video: {path}")
    table = Table(title="scopepilot simulate")
    for col in ("scenario", "controller", "robot", "error mean px", "inside R", "in view", "RCM max m",
                "unreachable", "× real time"):
        table.add_column(col, no_wrap=True)
    for m, _ in summary:
        table.add_row(m["scenario"], m["controller"], m["robot"], f"{m['pixel_error_mean_px']:.1f}", f"{m['inside_R_fraction']:.3f}",
                      f"{m['in_view_fraction']:.3f}", f"{m['rcm_error_max_m']:.1e}", str(m["unreachable_steps"]),
                      f"{m['realtime_factor']:.1f}")
    Console(width=max(120, Console().width)).print(table)
    for _, report in summary:
        print(f"report: {report}")
    if failed:
        raise typer.Exit(code=1)
