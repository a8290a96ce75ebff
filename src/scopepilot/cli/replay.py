"""``scopepilot replay``: re-run a run log's controller on its logged inputs and check the commands."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Optional

import typer
from rich.console import Console
from rich.markup import escape

from scopepilot.cli.app import app
from scopepilot.cli.errors import fail, warn
from scopepilot.outputs import OutputError, atomic_write_text, check_output_file

console = Console(soft_wrap=True)  # a long path is never wrapped mid-line
#: events printed (all are in the --out report)
LISTED_EVENTS = 20


@app.command(
    "replay",
    help=(
        "Re-run the controller recorded in the run log LOG (an MCAP file written by `scopepilot run`) on "
        "the logged observations and scope states, with the logged controller kind, parameters and camera, "
        "carrying its memory from period to period, and check that it reproduces the logged commands "
        "exactly (bit for bit). Reads a complete file or one cut by a crash or kill -9 (no summary, no "
        "footer): everything up to the last flush is replayed and the report says the file was cut. "
        "Prints the periods, the mismatches (with the largest absolute difference) and the supervisor "
        "events; --out writes the same as JSON. Exit code 0 when every command is reproduced, 1 when one "
        "differs, 2 for a missing or unreadable file or one that is not MCAP."
    ),
)
def replay(
    log: Path = typer.Argument(..., help="The run log (.mcap)."),
    out: Optional[Path] = typer.Option(None, "--out", "-o", help="Write the report as JSON to this file."),
) -> None:
    if not log.exists():
        fail(f"LOG: {log}: no such file")
    if log.is_dir():
        fail(f"LOG: {log} is a folder; give the run log's .mcap file")
    if out is not None:
        try:
            check_output_file(out, "--out", inputs=[log])
        except OutputError as err:
            fail(str(err))
    report = _replay(log)
    _print(report)
    if out is not None:
        atomic_write_text(out, json.dumps(report.to_dict(), indent=2, allow_nan=False) + "\n")
    if not report.exact:
        raise typer.Exit(code=1)


def _replay(log: Path):
    """The report, or a one-line error for a file that cannot be read as a run log."""
    try:  # imported here: the `live` extra (mcap, foxglove-sdk) is needed by this command only
        from scopepilot.runtime.log_reader import RunLogFormatError
        from scopepilot.runtime.replay import replay_log
    except ImportError as err:
        fail(f"replay needs the live extra (pip install 'scopepilot[live]'): {err}")
    try:
        return replay_log(log)
    except RunLogFormatError as err:
        fail(f"LOG: {err}")
    except OSError as err:
        fail(f"LOG: cannot read {log}: {err.strerror or err}")


def _print(report) -> None:
    span = "" if report.first_t_s is None else f" (t = {report.first_t_s:.3f} … {report.last_t_s:.3f} s)"
    console.print(f"{escape(report.path)}: {report.periods} periods{span}, {report.replayed} replayed, "
                  f"{report.skipped} without a command, controller {escape(', '.join(report.controllers) or 'none')}")
    if report.exact and report.replayed:
        console.print(f"commands reproduced exactly ({report.replayed} of {report.replayed})")
    elif report.exact:
        console.print("no command to replay")
    else:
        console.print(f"[red]{report.mismatches} period(s) differ[/red], max |difference| "
                      f"{report.max_abs_difference:.3g}")
        for m in report.listed:
            fields = escape(", ".join(m.fields))
            console.print(f"  t = {m.t_s:.6f} s: {fields} (|difference| {m.max_abs_difference:.3g})")
    if report.memory_resets:
        console.print(f"controller memory reset by the loop in {report.memory_resets} period(s)")
    console.print(f"supervisor events: {len(report.events)}")
    for e in report.events[:LISTED_EVENTS]:
        console.print(f"  t = {e['t']:.3f} s: {e['from']} → {e['to']} ({escape(e['cause'])})")
    if len(report.events) > LISTED_EVENTS:
        console.print(f"  … {len(report.events) - LISTED_EVENTS} more (all in --out)")
    if report.cut:
        warn(f"the file was cut ({report.cut_reason}): replayed up to its last complete flush")
    if report.periods == 0:
        warn("no complete period in the log")
