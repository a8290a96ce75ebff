"""``scopepilot emulate ur``: a UR controller (RTDE, ur-rtde's control script, the dashboard, port 30001) on loopback."""

from __future__ import annotations

import sys
from typing import Optional

import numpy as np
import typer
from rich.console import Console
from rich.markup import escape

from scopepilot.cli.emulate import emulate_app
from scopepilot.cli.errors import fail
from scopepilot.cli.options import six_angles_deg

console = Console(stderr=True, soft_wrap=True)

#: what can be typed while the emulator runs: command → (URFaults method, help)
COMMANDS = {
    "drop": ("drop_connection", "the link goes silent, both ways (a pulled cable)"),
    "restore": ("restore_connection", "the link carries data again"),
    "protective-stop": ("protective_stop", "the safety system stops the arm and the program"),
    "estop": ("emergency_stop", "the e-stop button is pressed"),
    "release-estop": ("release_emergency_stop", "the e-stop button is released (then power on, brake release)"),
    "stall": ("stall_timestamp", "the RTDE outputs freeze"),
    "resume": ("resume_timestamp", "the RTDE outputs move again"),
    "slow": ("slow_replies", "slow SECONDS: every reply leaves that much later"),
    "lose": ("lose_commands", "lose N: the next N command packages are never read (bunched by the network)"),
    "stop-script": ("stop_script", "the program stops, as from the pendant"),
}


def _start_joints(robot, scenario: str, joints_deg: Optional[str]) -> np.ndarray:
    if joints_deg is not None:
        return np.radians(six_angles_deg("--joints-deg", joints_deg))
    from scopepilot.sim.scenario import BUILTIN_SCENARIOS, builtin_scenario

    if scenario not in BUILTIN_SCENARIOS:
        fail(f"--scenario: {scenario!r} is not a built-in scenario; choose one of {sorted(BUILTIN_SCENARIOS)}")
    sol = robot.ikine_nearest(builtin_scenario(scenario).initial_flange_pose.matrix(), robot.home)
    if not sol.success:
        fail(f"--scenario: {scenario}'s start pose is out of reach of {robot.name} ({sol.reason})")
    return sol.q


@emulate_app.command(
    "ur",
    help=(
        "Emulate a Universal Robots controller on a loopback address: RTDE on port 30004 (the e-Series' 500 Hz "
        "or the CB3's 125 Hz), the script ports 30002/30003 running ur-rtde's uploaded control script through "
        "its RTDE registers (speedJ, servoJ, speedStop, the RTDE watchdog, isJointsWithinSafetyLimits), the "
        "dashboard on 29999, the primary interface's kinematics info (the arm's D-H table, which the driver reads "
        "as the factory calibration) on 30001. ur-rtde's RTDEControlInterface and RTDEReceiveInterface run against it unchanged. "
        "The emulated arm moves with the project's kinematic model, acceleration-limited, two controller periods "
        "behind the commands. It stands at --scenario's start pose (default IV-D, where "
        "setups/ur3e-emulator.yaml expects it) or at --joints-deg. While it runs, type a fault on stdin: "
        + ", ".join(COMMANDS) + ", status. Runs until Ctrl-C (stdin closed, it keeps serving)."
    ),
)
def emulate_ur(
    host: str = typer.Option("127.0.0.2", "--host", help="The loopback address to bind (127.0.0.x); each emulator "
                                                         "needs its own (the ports are fixed)."),
    robot: str = typer.Option("ur3e", "--robot", help="ur3e (e-Series, 500 Hz) or ur3 (CB3, 125 Hz)."),
    scenario: str = typer.Option("IV-D", "--scenario", help="Stand at this built-in scenario's start pose."),
    joints_deg: Optional[str] = typer.Option(None, "--joints-deg", help="Or stand at these six joints (deg), e.g. "
                                                                       "0,-90,90,-90,-90,0."),
    latency_periods: int = typer.Option(2, "--latency-periods", min=0, max=100,
                                        help="Controller periods from a command to the joints."),
    unlock_delay: float = typer.Option(5.0, "--unlock-delay", min=0.0, max=60.0,
                                       help="The dashboard unlocks a protective stop only this long after it (s)."),
) -> None:
    from scopepilot.emulators.ur import UREmulator
    from scopepilot.robot.registry import get_robot
    from scopepilot.robot.ur_options import SERIES

    if not host.startswith("127."):
        fail(f"--host: the emulator binds a loopback address (127.0.0.x), got {host!r}")
    if robot not in SERIES:
        fail(f"--robot: choose one of {sorted(SERIES)}, got {robot!r}")
    model = get_robot(robot)
    q0 = _start_joints(model, scenario, joints_deg)
    emu = UREmulator(host, model, q0, series=SERIES[robot], latency_periods=latency_periods,
                     unlock_delay_s=unlock_delay)
    try:
        emu.start()
    except OSError as err:
        fail(f"--host: {err}")
    c = emu.controller
    console.print(escape(f"emulate ur: {robot} ({c.series}, {c.rate_hz:g} Hz) on {host} (RTDE 30004, dashboard "
                         f"29999, primary 30001, scripts 30002/30003), joints {np.round(np.degrees(q0), 2).tolist()} deg; "
                         "Ctrl-C stops"))
    try:
        for line in sys.stdin:
            words = line.split()
            if not words:
                continue
            if words[0] == "status":
                with c.lock:
                    console.print(escape(f"t={c.time:.3f} s program={'running' if c.program_running else 'stopped'}"
                                         f" protective={c.protective} estop={c.emergency} q(deg)="
                                         f"{np.round(np.degrees(c.arm.q), 3).tolist()}"))
                continue
            if words[0] not in COMMANDS:
                console.print(escape(f"unknown command {words[0]!r}; type one of {', '.join(COMMANDS)}, status"))
                continue
            method, _ = COMMANDS[words[0]]
            try:
                args = [float(w) for w in words[1:]]
                getattr(emu.faults, method)(*args)
            except (TypeError, ValueError) as err:
                console.print(escape(f"{words[0]}: {err}"))
                continue
            console.print(escape(f"{words[0]}: done"))
        # end of input (stdin closed, e.g. run in the background): keep serving until Ctrl-C
        import threading

        threading.Event().wait()
    except KeyboardInterrupt:
        pass
    finally:
        emu.stop()
    console.print("emulate ur: stopped")
