"""``scopepilot emulate mycobot``: the myCobot Pro 600's ElephantRobot server on a loopback address, until Ctrl-C."""

from __future__ import annotations

import threading
from pathlib import Path
from typing import Optional

import typer
from rich.console import Console
from rich.markup import escape

from scopepilot.cli.emulate import emulate_app
from scopepilot.cli.errors import fail
from scopepilot.cli.options import six_angles_deg

console = Console(stderr=True, soft_wrap=True)


def _start_angles(setup: Optional[Path], angles: Optional[str]) -> list[float]:
    if setup is not None and angles is not None:
        fail("--setup, --angles: give one of them (where the emulated arm starts)")
    if angles is not None:
        return six_angles_deg("--angles", angles, " (J1…J6)")
    if setup is not None:
        from scopepilot.robot.mycobot_pro600 import MyCobotPro600
        from scopepilot.robot.mycobot_protocol import vendor_from_q
        from scopepilot.runtime.setup import SetupError, initial_joints, load_setup

        try:
            loaded = load_setup(setup)
        except SetupError as err:
            fail(str(err))
        return vendor_from_q(initial_joints(loaded.setup, MyCobotPro600()))
    return [0.0, -90.0, 90.0, -90.0, -90.0, 0.0]


@emulate_app.command(
    "mycobot",
    help=(
        "Emulate a myCobot Pro 600's controller: the ElephantRobot TCP server (pymycobot's line protocol, "
        "port 5001) on a loopback address, moving an emulated arm with the project's D-H model, the vendor's "
        "joint limits, 180°/s, 10 rad/s² and a 40 ms command latency. The arm starts at --angles (vendor "
        "degrees) or at a setup's initial joints (--setup, as `scopepilot run` would expect it). Point a setup "
        "with backend {kind: mycobot, host: <the address>} at it. Runs until Ctrl-C."
    ),
)
def emulate_mycobot(
    host: str = typer.Option("127.0.0.3", "--host", help="The loopback address to bind (127.0.0.x)."),
    port: int = typer.Option(5001, "--port", min=0, max=65535, help="The port (5001, the arm's; 0: a free one)."),
    setup: Optional[Path] = typer.Option(None, "--setup", help="Start at this setup's initial joints."),
    angles: Optional[str] = typer.Option(None, "--angles", help="Start at these six angles (deg), e.g. "
                                                                "0,-90,90,-90,-90,0."),
    latency_ms: float = typer.Option(40.0, "--latency-ms", min=0.0, max=1000.0, help="Command latency (ms)."),
) -> None:
    from scopepilot.emulators.mycobot import MyCobotEmulator

    if not host.startswith("127."):
        fail(f"--host: the emulator binds a loopback address (127.0.0.x), got {host!r}")
    start = _start_angles(setup, angles)
    try:
        emu = MyCobotEmulator(host, port, start, latency_s=latency_ms / 1e3)
    except OSError as err:
        fail(f"--host/--port: cannot listen on {host}:{port}: {err.strerror or err}")
    except ValueError as err:
        fail(f"--angles: {err}")
    with emu:
        console.print(escape(f"emulate mycobot: ElephantRobot server on {emu.address[0]}:{emu.address[1]}, arm at "
                             f"{', '.join(f'{a:g}' for a in start)} deg; Ctrl-C stops"))
        try:
            threading.Event().wait()
        except KeyboardInterrupt:
            pass
    console.print("emulate mycobot: stopped")
