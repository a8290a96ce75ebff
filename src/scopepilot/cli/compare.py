"""``scopepilot compare``: every controller on every scenario, one table."""

from __future__ import annotations

from pathlib import Path

import typer
from rich.console import Console
from rich.markup import escape
from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

from scopepilot.cli.app import app
from scopepilot.cli.errors import fail
from scopepilot.cli.simulate import EXIT_INTERRUPTED, check_out, locked, with_timing

console = Console(stderr=True, soft_wrap=True)  # a message is one line, never wrapped mid-path


def _expand(value: str, choices: tuple[str, ...], what: str) -> list[str]:
    """The names of a comma-separated ``--what`` list (or all); :func:`fail` on an unknown one or none."""
    items = list(choices) if value.strip() == "all" else [v.strip() for v in value.split(",") if v.strip()]
    bad = [v for v in items if v not in choices]
    if bad:
        fail(f"--{what}: unknown {', '.join(bad)}; choose from {', '.join(choices)} or all")
    if not items:  # e.g. --scenario ',': an empty table is no comparison
        fail(f"--{what}: no {what} given in {value!r}; name one or more of {', '.join(choices)}, or all")
    return list(dict.fromkeys(items))  # a name given twice is one run, not two identical rows


def _run(sims) -> list[dict]:
    """Run the planned simulators with a progress display; the rows done (fewer when interrupted)."""
    from scopepilot.sim.compare import run_planned

    with Progress(TextColumn("{task.description}"), BarColumn(), TextColumn("{task.completed}/{task.total}"),
                  TimeElapsedColumn(), console=console) as progress:
        runs = progress.add_task("runs", total=len(sims))
        steps = progress.add_task("steps", total=None)

        def on_run(label, done, total):
            progress.update(runs, completed=done, description=escape(f"runs: {label}"))

        rows = run_planned(sims, on_run=on_run, on_step=lambda d, t: progress.update(steps, completed=d, total=t))
        progress.update(runs, completed=len(rows), description="runs")
    return rows


@app.command(help="""Run every scenario × controller × robot pairing and compare them.

Writes compare.csv (every metric of every run, plus image_shake, roll_error_max_rad,
insertion_violations and definition_band_fraction, and each run's status and error),
compare.md (the table) and compare.png (centring error against image shake). Values may
be comma-separated lists or 'all'.

--out is checked and every pairing built before the first run; the folder is locked while
the comparison runs and an earlier comparison's three files are removed first. Ctrl-C or
SIGTERM writes the rows done so far, the stopped run marked 'interrupted', and exits 130;
a failed run is marked 'failed' and the command exits 1.""")
def compare(
    scenario: str = typer.Option("all", "--scenario", "-s", help="F2, IV-A, IV-B, IV-C, IV-D, IV-E, a list, or all."),
    controller: str = typer.Option("all", "--controller", "-c", help="space-vector, aehr, ibvs, a list, or all."),
    robot: str = typer.Option("ur3", "--robot", "-r", help="ur3, mycobot_pro600, a list, or all."),
    out: Path = typer.Option(Path("runs/compare"), "--out", "-o", help="Output folder."),
    duration: float = typer.Option(None, help="Override every scenario's duration (s), at most 3600."),
) -> None:
    from scopepilot.control.registry import CONTROLLERS
    from scopepilot.robot.registry import ROBOTS
    from scopepilot.sim.compare import COMPARE_FILES, plan_comparison, write_comparison
    from scopepilot.sim.scenario import BUILTIN_SCENARIOS, ScenarioError, builtin_scenario

    names = _expand(scenario, BUILTIN_SCENARIOS, "scenario")
    ctrls = _expand(controller, tuple(CONTROLLERS), "controller")
    robots = _expand(robot, tuple(ROBOTS), "robot")
    try:
        scenarios = with_timing([builtin_scenario(n) for n in names], duration, None)
        sims = plan_comparison(scenarios, ctrls, robots)
    except (ScenarioError, ValueError) as err:
        fail(str(err))
    check_out([out], [])
    try:
        with locked([out], COMPARE_FILES):
            rows = _run(sims)
            paths = write_comparison(rows, out, planned=len(sims))
    except KeyboardInterrupt:  # while writing: each file is whole or absent
        fail(f"interrupted while writing the comparison into {out}", code=EXIT_INTERRUPTED)
    except OSError as err:
        fail(f"--out: cannot write the comparison into {out}: {err}", code=1)
    print(paths["md"].read_text())
    for key in ("csv", "md", "png"):
        print(f"{key}: {paths[key]}")
    statuses = [r.get("status") for r in rows]
    if "interrupted" in statuses or len(rows) < len(sims):
        note = f"after {len(rows)} of {len(sims)} runs; the rows so far are in {paths['csv']}"
        console.print(f"[yellow]interrupted[/yellow] {escape(note)}")
        raise typer.Exit(code=EXIT_INTERRUPTED)
    if "failed" in statuses:
        fail("some runs failed; see the status and error columns of " + str(paths["csv"]), code=1)
