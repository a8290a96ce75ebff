"""The UR driver's figures against the UR emulator (issue 18), on the loopback interface, with ur-rtde's real clients.

The emulator runs in its own process (:class:`~scopepilot.emulators.ur.process.EmulatorProcess`;
an arm's controller is another machine, and ur-rtde's bindings hold the interpreter lock while
they block), the driver (:class:`~scopepilot.robot.ur_rtde_backend.URBackend`) in this one.

1. **Sustained command rate**: ``read_state`` + ``speedJ`` + kick at the UR3e's 500 Hz for a few
   seconds: periods per second, the speedJ commands the controller's script actually ran per
   second, the period's p50/p99 (ms).
2. **Command to motion**: from rest, the time from a speedJ to the first RTDE sample that shows
   the joint moving (ms): the emulator's two-period latency, the 2 ms RTDE cycle, the client's
   receive thread.
3. **The control period with perception running**: ``scopepilot run``'s path (LiveRun) on
   setups/ur3e-emulator.yaml (the digital twin of IV-D with the shipped detector) against the
   emulator, and the same setup on the simulated backend, interleaved: period error p99,
   skipped periods, inside R, mean pixel error (the emulator's over the simulated one's),
   the largest measured RCM error. The simulated backend runs twice: alone, and beside the
   same emulator and ur-rtde client load in another process (an arm held still at 500 Hz).
   On a real setup the controller is another machine; here its emulator and ur-rtde's
   polling receive threads take a third of a core of the two that perception shares, so
   the load-matched run is the one that isolates what the arm's latency and ramp cost.

Usage: ``PYTHONPATH=src python benchmarks/bench_driver_ur.py [--seconds S] [--skip-twin] [--twin-runs N]``
"""

from __future__ import annotations

import argparse
import contextlib
import subprocess
import sys
import tempfile
import time
import warnings
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "tests" / "robot"))  # the emulator kit of the driver's tests


def _rate(kit, seconds: float) -> None:
    with kit.emulator() as emu:
        arm = kit.backend(emu)
        try:
            arm.arm_watchdog(0.05)
            periods = []
            t0 = time.monotonic()
            n = 0
            while time.monotonic() - t0 < seconds:
                a = time.perf_counter()
                arm.read_state()
                arm.send_joint_velocity(np.full(6, 0.01 * np.sin(n * 0.002)), kit.DT)
                arm.kick()
                periods.append(time.perf_counter() - a)
                n += 1
                time.sleep(max(0.0, t0 + n * kit.DT - time.monotonic()))
            wall = time.monotonic() - t0
            ran = emu.state()["commands"].get(9, 0)
            arm.stop()
        finally:
            arm.close()
    ms = 1e3 * np.array(periods)
    print(f"sustained command rate: {n / wall:.0f} periods/s (target 500), {ran / wall:.0f} speedJ/s run by the "
          f"controller's script; driver time per period p50 {np.percentile(ms, 50):.2f} ms, "
          f"p99 {np.percentile(ms, 99):.2f} ms")


def _latency(kit, trials: int = 20) -> None:
    delays = []
    with kit.emulator() as emu:
        arm = kit.backend(emu)
        try:
            arm.arm_watchdog(0.1)
            for k in range(trials):
                sign = 1.0 if k % 2 == 0 else -1.0
                q0 = arm.read_state().q[0]
                t0 = time.perf_counter()
                arm.send_joint_velocity(np.array([sign * 0.5, 0, 0, 0, 0, 0]), kit.DT)
                while True:
                    s = arm.read_state()
                    if abs(s.q[0] - q0) > 1e-9:
                        delays.append(time.perf_counter() - t0)
                        break
                    if time.perf_counter() - t0 > 0.5:
                        break
                    arm.kick()
                    time.sleep(0.0002)
                arm.stop()
                time.sleep(0.05)
                arm.read_state()
                arm.kick()
        finally:
            arm.close()
    ms = 1e3 * np.array(delays)
    print(f"command to motion (speedJ to the first RTDE sample showing the joint move, {len(ms)} trials): "
          f"p50 {np.percentile(ms, 50):.1f} ms, p99 {np.percentile(ms, 99):.1f} ms (emulated latency 2 periods = 4 ms "
          "+ one 2 ms RTDE cycle + the acceleration's first step)")


def _simulated_setup(kit, path: Path) -> None:
    """The same setup file with the simulated backend standing where the emulator's arm stands."""
    import yaml

    data = yaml.safe_load(path.read_text())
    data["backend"] = {"kind": "simulated", "robot": data["backend"]["robot"],
                       "initial_joints_deg": [float(x) for x in np.degrees(kit.iv_d_start())]}
    path.write_text(yaml.safe_dump(data, sort_keys=False))


_LOAD = """
import sys, time, warnings
import numpy as np
sys.path.insert(0, sys.argv[1])
import ur_emulator_kit as kit
from scopepilot.robot.ur_options import URDriverOptions
from scopepilot.robot.ur_rtde_backend import URBackend
from scopepilot.robot.registry import get_robot
warnings.simplefilter("ignore")
arm = URBackend(sys.argv[2], get_robot("ur3e"), URDriverOptions())
arm.arm_watchdog(0.05)
print("ready", flush=True)
kit.stream(arm, np.zeros(6), float(sys.argv[3]))
arm.stop()
arm.close()
"""


@contextlib.contextmanager
def _emulator_load(emu, seconds: float):
    """The driver's host load without its arm: a ur-rtde client holding the emulated arm still, in another process."""
    proc = subprocess.Popen([sys.executable, "-c", _LOAD, str(REPO / "tests" / "robot"), emu.host, str(seconds)],
                            stdout=subprocess.PIPE, text=True)
    try:
        if proc.stdout.readline().strip() != "ready":
            raise RuntimeError("the load client did not connect to the emulator")
        yield
    finally:
        proc.wait(timeout=seconds + 10.0)


def _twin(kit, seconds: float, runs: int) -> None:
    from scopepilot.runtime.live import LiveRun
    from scopepilot.runtime.setup import load_setup

    variants = ("emulator", "simulated", "simulated beside the load")
    figures = {v: [] for v in variants}
    for _ in range(runs):  # interleaved, so that all see the same host
        for variant in variants:
            with kit.emulator(realtime_priority=30) as emu, tempfile.TemporaryDirectory() as tmp:
                path = kit.setup_file(Path(tmp), emu.host, control={"realtime_priority": 20})
                if variant != "emulator":
                    _simulated_setup(kit, path)
                live = LiveRun(load_setup(path), keys=kit.HeldPedal())
                load = _emulator_load(emu, seconds + 3.0) if variant.endswith("load") else contextlib.nullcontext()
                with load, warnings.catch_warnings():
                    warnings.simplefilter("ignore", UserWarning)
                    s = live.run(seconds)
            figures[variant].append(s)
            faults = [f"{e.time - s.t_start:.2f} s {e.cause.value}" for e in s.events if e.target.value == "FAULT"]
            print(f"  {variant:26s}: inside R {s.inside_R_fraction:.3f}, mean pixel error {s.pixel_error_mean_px:.1f} px, "
                  f"largest RCM error {s.rcm_error_max_mm:.3f} mm, period error p99 {s.period_error_p99_ms:.2f} ms, "
                  f"{s.skipped_periods} skipped, camera {s.camera_rate_hz:.1f} Hz, capture to command p50 "
                  f"{s.capture_to_command_p50_ms:.0f} ms, final {s.final_state}"
                  + (f" (FAULT {'; '.join(faults)})" if faults else ""))
    emu, sim, matched = (figures[v] for v in variants)

    def mean(runs, key):
        return float(np.mean([getattr(r, key) for r in runs]))

    px = {v: mean(figures[v], "pixel_error_mean_px") for v in variants}
    print(f"control period with perception (LiveRun, digital twin of IV-D, shipped detector, {seconds:g} s at 500 Hz, "
          f"{runs} runs each, interleaved): inside R emulator {mean(emu, 'inside_R_fraction'):.3f}, simulated "
          f"{mean(sim, 'inside_R_fraction'):.3f}, simulated beside the load {mean(matched, 'inside_R_fraction'):.3f}; "
          f"mean pixel error {px['emulator']:.1f} px against {px['simulated beside the load']:.1f} px beside the load "
          f"(ratio {px['emulator'] / px['simulated beside the load']:.2f}) and {px['simulated']:.1f} px alone "
          f"(ratio {px['emulator'] / px['simulated']:.2f}); largest RCM error {max(r.rcm_error_max_mm for r in emu):.3f} mm; "
          f"emulator period error p99 {mean(emu, 'period_error_p99_ms'):.2f} ms; "
          f"FAULT in {sum(r.final_state == 'FAULT' for r in emu)} of {runs}")


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seconds", type=float, default=3.0)
    p.add_argument("--skip-twin", action="store_true")
    p.add_argument("--twin-runs", type=int, default=3, help="runs of each variant (emulator, simulated, simulated beside the load)")
    a = p.parse_args(argv if argv is not None else [])
    try:
        import rtde_control  # noqa: F401
    except ImportError:
        print("bench_driver_ur: ur-rtde is not installed (pip install 'scopepilot[robots]'); skipped")
        return
    import ur_emulator_kit as kit

    print("UR driver against the UR emulator (ur-rtde 1.6.5, loopback)")
    _rate(kit, a.seconds)
    _latency(kit)
    if not a.skip_twin:
        _twin(kit, 2 * a.seconds, a.twin_runs)


if __name__ == "__main__":
    main(sys.argv[1:])
