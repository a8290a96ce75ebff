"""``scopepilot compare``: every controller on every scenario, one table."""

from __future__ import annotations

from pathlib import Path

import typer
from rich.console import Console
from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

from scopepilot.cli.app import app

console = Console(stderr=True)


def _expand(value: str, choices: tuple[str, ...], what: str) -> list[str]:
    items = list(choices) if value == "all" else [v.strip() for v in value.split(",") if v.strip()]
    bad = [v for v in items if v not in choices]
    if bad:
        console.print(f"[red]error:[/red] --{what}: unknown {', '.join(bad)}; choose from {', '.join(choices)} or all")
        raise typer.Exit(code=2)
    return items


@app.command(help="""Run every scenario × controller × robot pairing and compare them.

Writes compare.csv (every metric of every run, plus image_shake, roll_error_max_rad,
insertion_violations and definition_band_fraction), compare.md (the table) and
compare.png (centring error against image shake). Values may be comma-separated lists
or 'all'.""")
def compare(
    scenario: str = typer.Option("all", "--scenario", "-s", help="F2, IV-A, IV-B, IV-C, IV-D, IV-E, a list, or all."),
    controller: str = typer.Option("all", "--controller", "-c", help="space-vector, aehr, ibvs, a list, or all."),
    robot: str = typer.Option("ur3", "--robot", "-r", help="ur3, mycobot_pro600, a list, or all."),
    out: Path = typer.Option(Path("runs/compare"), "--out", "-o", help="Output folder."),
    duration: float = typer.Option(None, help="Override every scenario's duration (s)."),
) -> None:
    from scopepilot.control.registry import CONTROLLERS
    from scopepilot.robot.registry import ROBOTS
    from scopepilot.sim.compare import run_comparison, write_comparison
    from scopepilot.sim.scenario import BUILTIN_SCENARIOS, ScenarioError, builtin_scenario

    names = _expand(scenario, BUILTIN_SCENARIOS, "scenario")
    ctrls = _expand(controller, tuple(CONTROLLERS), "controller")
    robots = _expand(robot, tuple(ROBOTS), "robot")
    try:
        scenarios = [builtin_scenario(n) for n in names]
        if duration is not None:
            scenarios = [type(sc).model_validate({**sc.model_dump(), "duration": duration}) for sc in scenarios]
        with Progress(TextColumn("{task.description}"), BarColumn(), TextColumn("{task.completed}/{task.total}"),
                      TimeElapsedColumn(), console=console) as progress:
            runs = progress.add_task("runs", total=len(names) * len(ctrls) * len(robots))
            steps = progress.add_task("steps", total=None)

            def on_run(label, done, total):
                progress.update(runs, completed=done, description=f"runs: {label}")

            rows = run_comparison(scenarios, ctrls, robots, on_run=on_run,
                                  on_step=lambda d, t: progress.update(steps, completed=d, total=t))
            progress.update(runs, completed=len(rows), description="runs")
    except (ScenarioError, ValueError) as err:
        console.print(f"[red]error:[/red] {err}")
        raise typer.Exit(code=2)
    paths = write_comparison(rows, out)
    print(paths["md"].read_text())
    for key in ("csv", "md", "png"):
        print(f"{key}: {paths[key]}")
