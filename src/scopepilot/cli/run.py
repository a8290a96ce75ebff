"""``scopepilot run --config setup.yaml``: the live system, on the arm and the camera the setup names."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Optional

import typer
from rich.console import Console
from rich.markup import escape

from scopepilot.cli.app import app
from scopepilot.cli.errors import fail, finite_option, warn

console = Console(stderr=True, soft_wrap=True)

#: exit code of a run stopped by Ctrl-C or SIGTERM (128 + SIGINT, as shells report it)
EXIT_INTERRUPTED = 130


@app.command(
    "run",
    help=(
        "Run the live system from a setup file: the one control loop at the control rate (500 Hz on a UR "
        "e-Series, 125 Hz on a CB3) on the backend the setup names (simulated, ur through ur-rtde, mycobot "
        "through pymycobot; `scopepilot emulate` stands in for an arm), perception in its own process on the camera it names (an OpenCV device index or URL, "
        "a video file or image folder played at its frame rate, or digital-twin: the scope's view rendered "
        "every frame from the simulated arm's measured joints, a scenario's instruments moving the tips), the "
        "safety supervisor and the operator's enable sources. Starts DISABLED: motion needs every required "
        "enable source (or operator.auto_enable on a simulated arm). --duration bounds the run; Ctrl-C or "
        "SIGTERM stops the arm, then perception, and closes the log (exit 130). See setups/ for examples and "
        "docs/runtime.md for the format."
    ),
)
def run(
    config: Path = typer.Option(..., "--config", "-c", help="The setup file (YAML)."),
    duration: Optional[float] = typer.Option(None, "--duration", help="Stop after this many seconds (default: "
                                                                       "until Ctrl-C or SIGTERM)."),
    log: Optional[Path] = typer.Option(None, "--log", help="Write the run log (MCAP) here (default: the setup's "
                                                           "log.path, or none)."),
    frames: Optional[float] = typer.Option(None, "--log-frames", help="Camera frames kept in the log per second "
                                                                      "(default: the setup's; none keeps no video)."),
    summary: Optional[Path] = typer.Option(None, "--summary", help="Write the run's figures (JSON) here."),
    threads: int = typer.Option(1, "--threads", min=1, help="ONNX Runtime threads of the perception process."),
    console_port: Optional[int] = typer.Option(None, "--console", min=0, max=65535, metavar="PORT",
                                               help="Serve the operator console on 127.0.0.1:PORT (0: a free port): "
                                                    "the live view, the state, enable / hold / reset / stop. Its stop "
                                                    "is a software stop, not an e-stop."),
) -> None:
    from scopepilot.outputs import sigterm_as_interrupt
    from scopepilot.runtime.live import LiveRun
    from scopepilot.runtime.perception_process import PerceptionError
    from scopepilot.runtime.setup import SetupError, load_setup

    finite_option(duration, "--duration", positive=True)
    finite_option(frames, "--log-frames", positive=True)
    try:
        loaded = load_setup(config)
    except SetupError as err:
        fail(str(err))
    for out, option in ((log, "--log"), (summary, "--summary")):
        if out is not None and (out.resolve() == config.resolve() or out.is_dir()):
            fail(f"{option}: {out} is the setup file or a folder; give a new file name")
    live = LiveRun(loaded, log_path=log, frame_rate_hz=frames, threads=threads, console_port=console_port)
    status = "ok"
    try:
        with sigterm_as_interrupt():
            console.print(escape(f"run: {loaded.setup.name}: {loaded.setup.backend.kind} {loaded.setup.backend.robot} "
                                 f"at {float(loaded.setup.control.rate_hz):g} Hz, camera {loaded.setup.camera.kind}"
                                 + (f" for {duration:g} s" if duration else " until Ctrl-C")))
            live.run(duration, on_start=lambda: _started(live))
    except KeyboardInterrupt:
        status = "interrupted"
    except PerceptionError as err:
        fail(f"camera/perception: {err}", code=1)
    except Exception as err:  # the arm is stopped and the log closed (LiveRun.run's finally)
        fail(f"run failed: {type(err).__name__}: {err}", code=1)
    result = live.summary
    if result.scheduler.startswith("normal ("):
        warn(f"control.realtime_priority: not applied, the loop ran under the {result.scheduler}")
    _print(result)
    if summary is not None:
        summary.parent.mkdir(parents=True, exist_ok=True)
        summary.write_text(json.dumps(result.as_json(), indent=2) + "\n")
    if status == "interrupted":
        raise typer.Exit(code=EXIT_INTERRUPTED)


def _started(live) -> None:
    if live.server is not None:
        console.print(escape(f"console: {live.server.url}"))


def _fmt(x: float, nd: int = 2) -> str:
    return "–" if x is None or (isinstance(x, float) and not math.isfinite(x)) else f"{x:.{nd}f}"


def _print(s) -> None:
    lines = [
        f"{s.periods} periods in {s.duration_s:.1f} s at {s.control_rate_hz:g} Hz ({s.skipped_periods} skipped); "
        f"period error p50 {_fmt(s.period_error_p50_ms, 3)} ms, p99 {_fmt(s.period_error_p99_ms, 3)} ms, "
        f"max {_fmt(s.period_error_max_ms, 3)} ms; compute p99 {_fmt(s.compute_p99_ms, 3)} ms; "
        f"control thread {s.scheduler}",
        f"camera: {s.results} frames perceived ({_fmt(s.camera_rate_hz, 1)} Hz), {s.frames_dropped} of "
        f"{s.frames_captured} captured dropped; capture to command p50 {_fmt(s.capture_to_command_p50_ms, 1)} ms, "
        f"p99 {_fmt(s.capture_to_command_p99_ms, 1)} ms",
        f"tracking {_fmt(100 * s.tracking_fraction, 1)} % of periods; inside R {_fmt(s.inside_R_fraction, 3)}; "
        f"pixel error mean {_fmt(s.pixel_error_mean_px, 1)} px; largest measured RCM error "
        f"{_fmt(s.rcm_error_max_mm, 3)} mm; final state {s.final_state}",
    ]
    for e in s.events:
        lines.append(f"  t = {e.time - s.t_start:7.3f} s  {e.source.value} → "
                     f"{e.target.value} ({e.cause.value})")
    for line in lines:
        console.print(escape(line))
