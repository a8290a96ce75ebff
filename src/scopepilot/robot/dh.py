"""Standard Denavit–Hartenberg serial arms (DESIGN.md §3).

Each link ``i`` contributes ``A_i(θ_i) = Rz(θ_i) · Tz(d_i) · Tx(a_i) · Rx(α_i)`` with
``θ_i = q_i + offset_i``: ``q`` are the joint readings, and the joint limits apply to
``q``. A subclass per robot holds its D-H table, as in the Robotics Toolbox for Python.
"""

from __future__ import annotations

import math

import numpy as np

from scopepilot.robot import _kernels


class DHRobot:
    """A 6-DOF revolute arm given by a standard D-H table.

    Parameters
    ----------
    name : str
        Registry name, e.g. ``"ur3"``.
    alpha, a, d, offset : (6,) array_like
        D-H parameters: twist α (rad), length a (m), offset d (m), joint zero offset (rad).
    qlim : (2, 6) array_like
        Lower and upper joint-position limits on the readings ``q`` (rad).
    qd_max : (6,) array_like
        Joint speed limits (rad/s).
    """

    name: str = "dh"

    def __init__(self, name, alpha, a, d, offset, qlim, qd_max, description: str = "", home=None):
        self.name = name
        self.description = description
        self.alpha = np.asarray(alpha, dtype=float)
        self.a = np.asarray(a, dtype=float)
        self.d = np.asarray(d, dtype=float)
        self.offset = np.asarray(offset, dtype=float)
        self.qlim = np.asarray(qlim, dtype=float)
        self.qd_max = np.asarray(qd_max, dtype=float)
        #: a typical working posture; the IK branch nearest it starts a scenario
        self.home = np.zeros(6) if home is None else np.asarray(home, dtype=float)
        if self.alpha.shape != (6,) or self.qlim.shape != (2, 6) or self.qd_max.shape != (6,):
            raise ValueError(f"{name}: a 6-joint D-H table needs (6,) parameters and (2, 6) limits")
        ur_geometry = (
            np.allclose(self.alpha, [np.pi / 2, 0, 0, np.pi / 2, -np.pi / 2, 0])
            and np.allclose(self.a[[0, 3, 4, 5]], 0)
            and np.allclose(self.d[[1, 2]], 0)
        )
        if not ur_geometry:
            raise ValueError(f"{name}: the closed-form IK needs the UR geometry (joints 2, 3, 4 parallel)")
        # One packed table for the compiled kernels: rows alpha, a, d, offset.
        self.dh_table = np.ascontiguousarray(np.stack([self.alpha, self.a, self.d, self.offset]))

    n = 6

    def __repr__(self) -> str:
        return f"{type(self).__name__}(name={self.name!r})"

    # ------------------------------------------------------------------ kinematics
    def fkine(self, q: np.ndarray) -> np.ndarray:
        """Pose ``base_T_flange`` (4×4, m) of the flange (frame 6) at joint readings ``q`` (rad)."""
        return _kernels.fkine(self.dh_table, np.asarray(q, dtype=float))

    def fkine_all(self, q: np.ndarray) -> np.ndarray:
        """Poses ``base_T_i`` of frames 0…6, shape (7, 4, 4)."""
        return _kernels.fkine_all(self.dh_table, np.asarray(q, dtype=float))

    def jacobian(self, q: np.ndarray) -> np.ndarray:
        """Geometric Jacobian (6×6) of the flange in the base frame: ``[v; ω] = J(q)·q̇``."""
        return _kernels.jacobian(self.dh_table, np.asarray(q, dtype=float))

    # ------------------------------------------------------------------ limits
    def within_limits(self, q: np.ndarray, tol: float = 1e-9) -> bool:
        """True when every joint reading lies inside its position limits."""
        return _kernels.within_limits(self.qlim, np.asarray(q, dtype=float), tol)

    def limit_violations(self, q: np.ndarray, tol: float = 1e-9) -> list[str]:
        """Human-readable list of the joints outside their limits (empty when none)."""
        q = np.asarray(q, dtype=float)
        out = []
        for i in range(6):
            lo, hi = self.qlim[0, i], self.qlim[1, i]
            if not lo - tol <= q[i] <= hi + tol:
                out.append(
                    f"joint {i + 1} at {math.degrees(q[i]):.1f}° outside "
                    f"[{math.degrees(lo):.0f}°, {math.degrees(hi):.0f}°]"
                )
        return out

    # ------------------------------------------------------------------ inverse kinematics
    def ikine_all(self, base_T_flange: np.ndarray, q_near: np.ndarray | None = None) -> np.ndarray:
        """Every closed-form IK branch (up to 8) inside the joint limits, shape (k, 6).

        The arms here have the UR geometry (joints 2, 3, 4 parallel, d2 = d3 = 0), so the
        inverse is closed form: two shoulder, two wrist and two elbow choices. Each branch
        is returned once, its joint angles wrapped (±2π) to the value inside the limits
        nearest ``q_near`` (zero when not given). At a wrist singularity (θ5 = 0) joint 6
        is taken from ``q_near``. Next to a wrist or elbow singularity (|sin θ5| or
        1 − |cos θ3| below 1e-6), where the closed form loses digits, each branch is polished
        by Gauss-Newton steps and kept only if it then meets the pose within 1e-11. An unreachable pose gives an empty array.
        """
        q_near = np.zeros(6) if q_near is None else np.asarray(q_near, dtype=float)
        sols, ok = _kernels.ik_branches(self.dh_table, self.qlim, np.asarray(base_T_flange, dtype=float), q_near)
        return sols[ok]

    def ikine(self, base_T_flange: np.ndarray, q_near: np.ndarray) -> np.ndarray | None:
        """The IK branch nearest ``q_near`` inside the joint limits, or ``None`` if unreachable.

        Both arguments must be float arrays (4×4 and (6,)): this is the 500 Hz path.
        """
        q, found = _kernels.ik_nearest(self.dh_table, self.qlim, base_T_flange, q_near)
        return q if found else None

    def to_rtb(self):
        """The same arm as a ``roboticstoolbox.DHRobot`` (the reference implementation)."""
        import roboticstoolbox as rtb

        links = [
            rtb.RevoluteDH(d=self.d[i], a=self.a[i], alpha=self.alpha[i], offset=self.offset[i], qlim=self.qlim[:, i])
            for i in range(6)
        ]
        return rtb.DHRobot(links, name=self.name)
