"""Benchmark of the kinematic core (issue 2): controller step, closed-form IK vs ik_LM, sim real-time factor.

Run with ``make bench`` or ``python benchmarks/bench_core.py``. Figures are medians over
many repetitions on this machine; the IK comparison runs both solvers on the same poses
in the same process, so their ratio is what to compare across machines.
"""

from __future__ import annotations

import statistics
import time

import numpy as np


def _median_us(fn, repeat: int, inner: int = 50) -> float:
    samples = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        for _ in range(inner):
            fn()
        samples.append((time.perf_counter() - t0) / inner * 1e6)
    return statistics.median(samples)


def bench_controller_step() -> dict:
    from scopepilot.control.space_vector_controller import space_vector_control
    from scopepilot.control.state import ControllerMemory, ScopeState, TipObservation
    from scopepilot.sim.loop import ClosedLoopSimulator
    from scopepilot.sim.scenario import builtin_scenario

    sim = ClosedLoopSimulator(builtin_scenario("IV-D"))  # three instruments
    sc = sim.scenario
    q, lens = sim.arm.measure()
    tips = np.stack([i.trajectory.positions(np.array([0.3]))[0] for i in sc.instruments])
    R = lens.base_T_cam[:3, :3]
    cam_p = (tips - lens.p_cam) @ R
    cam = sim.camera
    uv = np.stack([cam.fu * cam_p[:, 0] / cam_p[:, 2] + cam.u0, cam.fv * cam_p[:, 1] / cam_p[:, 2] + cam.v0], axis=1)
    obs = TipObservation(uv=uv, cam_p=cam_p)
    r_t = sc.tissue.distance_along(sim.geometry.p_rcm, lens.z_eef)
    scope = ScopeState(base_R_cam=R, z_eef=lens.z_eef, insertion=lens.insertion, tissue_distance=r_t,
                       psi=lens.psi, psi_ref=sc.psi_ref)
    memory = ControllerMemory()
    safety = sim.arm.safety
    dt = sc.dt

    def control():
        return space_vector_control(obs, scope, memory, cam, sc.controller)

    cmd = control()

    def plan():
        return safety.plan(q, lens, lens.p_cam + cmd.p_cam_dot * dt, cmd.psi_target, dt)

    def step():
        c = control()
        return safety.plan(q, lens, lens.p_cam + c.p_cam_dot * dt, c.psi_target, dt)

    step()
    return {
        "controller_law_us": _median_us(control, 40),
        "rcm_map_ik_joint_velocity_us": _median_us(plan, 40),
        "controller_step_us": _median_us(step, 40),
    }


def bench_ik(n_poses: int = 200) -> dict:
    from scopepilot.robot.registry import get_robot

    out = {}
    rng = np.random.default_rng(0)
    for name in ("ur3", "mycobot_pro600"):
        arm = get_robot(name)
        ets = arm.to_rtb().ets()
        qs = rng.uniform(np.maximum(arm.qlim[0], -np.pi), np.minimum(arm.qlim[1], np.pi), size=(n_poses, 6))
        poses = [arm.fkine(q) for q in qs]
        seeds = qs + rng.normal(0.0, 0.1, size=qs.shape)  # both solvers start near the answer
        for T, s in zip(poses[:5], seeds[:5]):
            arm.ikine(T, s)
            ets.ik_LM(T, q0=s)
        t_cf, t_lm, lm_ok, cf_ok = [], [], 0, 0
        for T, s in zip(poses, seeds):
            t0 = time.perf_counter()
            for _ in range(20):
                q = arm.ikine(T, s)
            t_cf.append((time.perf_counter() - t0) / 20 * 1e6)
            cf_ok += q is not None and np.allclose(arm.fkine(q), T, atol=1e-9)
            t0 = time.perf_counter()
            for _ in range(20):
                sol = ets.ik_LM(T, q0=s)
            t_lm.append((time.perf_counter() - t0) / 20 * 1e6)
            lm_ok += bool(sol.success)
        cf, lm = statistics.median(t_cf), statistics.median(t_lm)
        out[name] = {"closed_form_us": cf, "ik_LM_us": lm, "speedup": lm / cf,
                     "closed_form_success": cf_ok / n_poses, "ik_LM_success": lm_ok / n_poses}
    return out


def bench_realtime_factor() -> dict:
    from scopepilot.sim.loop import ClosedLoopSimulator
    from scopepilot.sim.scenario import builtin_scenario

    sc = builtin_scenario("IV-C")
    ClosedLoopSimulator(sc).run()  # warm-up (JIT caches)
    runs = []
    for _ in range(3):
        t0 = time.perf_counter()
        res = ClosedLoopSimulator(sc).run()
        wall = time.perf_counter() - t0
        runs.append((wall, res.metrics["steps"]))
    wall, steps = min(runs)
    return {"scenario": "IV-C", "simulated_s": steps * sc.dt, "wall_s": wall,
            "realtime_factor": steps * sc.dt / wall, "step_us": wall / steps * 1e6}


def main() -> None:
    print("== scopepilot kinematic core ==")
    c = bench_controller_step()
    print(f"controller law (tracking + depth, 3 instruments): {c['controller_law_us']:.1f} µs")
    print(f"RCM map + closed-form IK + joint velocities:      {c['rcm_map_ik_joint_velocity_us']:.1f} µs")
    print(f"one controller step (all of the above):           {c['controller_step_us']:.1f} µs   (target < 50 µs)")
    for name, r in bench_ik().items():
        print(f"IK {name:15s} closed form {r['closed_form_us']:.2f} µs, ik_LM {r['ik_LM_us']:.2f} µs, "
              f"ratio {r['speedup']:.1f}x (target ≥ 5x); success {r['closed_form_success']:.0%} / {r['ik_LM_success']:.0%}")
    rt = bench_realtime_factor()
    print(f"simulate IV-C: {rt['simulated_s']:.0f} s simulated in {rt['wall_s']:.2f} s wall, "
          f"real-time factor {rt['realtime_factor']:.1f} (target > 20), {rt['step_us']:.0f} µs per step incl. metrics")


if __name__ == "__main__":
    main()
