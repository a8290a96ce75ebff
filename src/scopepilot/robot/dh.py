"""Standard Denavit–Hartenberg serial arms and their inverse kinematics (DESIGN.md §3).

Each link ``i`` contributes ``A_i(θ_i) = Rz(θ_i) · Tz(d_i) · Tx(a_i) · Rx(α_i)`` with
``θ_i = q_i + offset_i``: ``q`` are the joint readings, and the joint limits apply to
``q``. A subclass per robot holds its D-H table, as in the Robotics Toolbox for Python.

- :class:`DHRobot` is any 6-joint revolute arm given by a standard D-H table: forward
  kinematics, the Jacobian, limits, and a numerical IK (:meth:`DHRobot.ikine_LM`).
- :class:`URTypeRobot` is the D-H arm of Universal Robots' geometry (joints 2, 3 and 4
  parallel, ``d2 = d3 = 0``), which has a closed-form IK of up to eight branches
  (:meth:`URTypeRobot.ikine_a`). The UR3 and the myCobot Pro 600 are of this type.

Every IK solver returns an :class:`IKSolution` (success, joints, residual, reason), as
robotics-toolbox-python's do; :meth:`DHRobot.ikine_nearest` is the arm's own solver (the
closed form where it exists), the one the safety layer calls at every control step.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass

import numpy as np

from scopepilot.robot import _kernels

_IKINE_WARNED = False  # the deprecated DHRobot.ikine warns once per process

#: the words for the status codes of the IK kernels
IK_REASONS = {
    _kernels.IK_SUCCESS: "",
    _kernels.IK_OUT_OF_REACH: "out of reach",
    _kernels.IK_JOINT_LIMITS: "outside joint limits",
    _kernels.IK_WRIST_SINGULAR: "wrist singular: next to θ5 = 0 no branch meets the pose",
    _kernels.IK_ELBOW_STRETCHED: "out of reach: the elbow is stretched",
    _kernels.IK_NOT_FINITE: "pose not finite",
    _kernels.IK_NO_CONVERGENCE: "no convergence: out of reach, or started too far from a solution",
}


@dataclass(frozen=True, slots=True)
class IKSolution:
    """The result of an inverse-kinematics solve (as ``roboticstoolbox``'s ``IKSolution``).

    Attributes
    ----------
    q : (6,) ndarray
        Joint solution (rad). On failure: NaN from the closed form (there is no branch),
        the last iterate from a numerical solver.
    success : bool
        True when ``q`` reaches the pose inside the joint limits.
    position_residual : float
        Distance between the pose reached at ``q`` and the requested one (m); NaN when
        there is no ``q``.
    orientation_residual : float
        Angle of the rotation between the two (rad); NaN when there is no ``q``.
    reason : str
        Why it failed (``"out of reach"``, ``"outside joint limits"``, ``"wrist singular…"``,
        ``"pose not finite"``, ``"no convergence…"``); ``""`` on success.
    solver : str
        ``"closed-form"`` or ``"LM"``.
    iterations : int
        Iterations of a numerical solver (0 for the closed form).
    branches : int
        Closed-form branches inside the joint limits (0 for a numerical solver).

    Examples
    --------
    >>> import numpy as np
    >>> from scopepilot.robot import UR3
    >>> arm = UR3()
    >>> sol = arm.ikine_nearest(arm.fkine(arm.home), arm.home)
    >>> sol.success, sol.reason, bool(sol.position_residual < 1e-12)
    (True, '', True)
    >>> far = np.eye(4); far[:3, 3] = [0.9, 0.0, 0.2]
    >>> arm.ikine_nearest(far, arm.home).reason
    'out of reach'
    """

    q: np.ndarray
    success: bool
    position_residual: float
    orientation_residual: float
    reason: str
    solver: str
    iterations: int = 0
    branches: int = 0

    @property
    def residual(self) -> float:
        """The larger of the two residuals (m or rad), as one figure."""
        return max(self.position_residual, self.orientation_residual)


class DHRobot:
    """A 6-joint revolute arm given by a standard D-H table (any geometry).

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
    description : str, optional
        One line naming the arm and the source of its table.
    home : (6,) array_like, optional
        A typical working posture (rad); the IK solution nearest it starts a scenario.

    Examples
    --------
    A Puma 560 (a spherical wrist, not UR geometry), its table as in Corke's toolbox; the
    IK is numerical:

    >>> import math, numpy as np
    >>> pi = math.pi
    >>> puma = DHRobot("puma560", alpha=[pi / 2, 0, -pi / 2, pi / 2, -pi / 2, 0],
    ...                a=[0, 0.4318, 0.0203, 0, 0, 0], d=[0.6718, 0, 0.15005, 0.4318, 0, 0],
    ...                offset=[0] * 6, qlim=[[-pi] * 6, [pi] * 6], qd_max=[pi] * 6)
    >>> q = np.array([0.1, 0.7, -0.4, 0.2, 0.6, -0.3])
    >>> sol = puma.ikine_nearest(puma.fkine(q), q + 0.05)
    >>> sol.success, sol.solver, bool(np.allclose(puma.fkine(sol.q), puma.fkine(q), atol=1e-10))
    (True, 'LM', True)
    """

    name: str = "dh"
    n = 6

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
        shapes = (self.alpha.shape, self.a.shape, self.d.shape, self.offset.shape, self.qd_max.shape, self.home.shape)
        if any(s != (6,) for s in shapes) or self.qlim.shape != (2, 6):
            raise ValueError(f"{name}: a 6-joint D-H table needs (6,) parameters and (2, 6) limits")
        if not np.all(np.isfinite(self.dh_rows())) or not np.all(self.qd_max > 0):
            raise ValueError(f"{name}: D-H parameters must be finite and joint speed limits positive")
        if not np.all(self.qlim[0] < self.qlim[1]):
            raise ValueError(f"{name}: each lower joint limit must be below the upper one")
        # One packed table for the compiled kernels: rows alpha, a, d, offset.
        self.dh_table = np.ascontiguousarray(np.stack([self.alpha, self.a, self.d, self.offset]))

    def dh_rows(self) -> np.ndarray:
        """The D-H table as rows α, a, d, offset, shape (4, 6)."""
        return np.stack([self.alpha, self.a, self.d, self.offset])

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
    def ikine_LM(self, base_T_flange: np.ndarray, q0: np.ndarray, tol: float = 1e-12,
                 max_iter: int = 100) -> IKSolution:
        """Numerical IK (Levenberg–Marquardt) from ``q0``, for any D-H geometry.

        Parameters
        ----------
        base_T_flange : (4, 4) array
            Requested flange pose (m).
        q0 : (6,) array
            Start (rad); the solution found is the one ``q0`` flows to, normally the
            nearest. Joint angles are wrapped (±2π) towards ``q0`` inside the limits.
        tol : float
            Largest pose error accepted, per component (m, rad).
        max_iter : int
            Iterations before giving up.

        Returns
        -------
        IKSolution
            ``solver == "LM"``; on failure ``q`` is the last iterate and ``reason`` says
            ``"no convergence…"`` or ``"outside joint limits"``.
        """
        q, code, it, rp, ro = _kernels.ik_lm(self.dh_table, self.qlim, np.asarray(base_T_flange, dtype=float),
                                             np.asarray(q0, dtype=float), float(tol), int(max_iter))
        return IKSolution(q=q, success=code == _kernels.IK_SUCCESS, position_residual=rp, orientation_residual=ro,
                          reason=IK_REASONS[code], solver="LM", iterations=it)

    def ikine_nearest(self, base_T_flange: np.ndarray, q_near: np.ndarray) -> IKSolution:
        """The arm's own IK: the solution nearest ``q_near`` (rad) for pose ``base_T_flange`` (4×4, m).

        On a general D-H arm this is :meth:`ikine_LM` started at ``q_near``;
        :class:`URTypeRobot` answers in closed form. Test ``.success`` before using ``.q``.
        """
        return self.ikine_LM(base_T_flange, q_near)

    def ikine(self, base_T_flange: np.ndarray, q_near: np.ndarray) -> np.ndarray | None:
        """Deprecated: :meth:`ikine_nearest` gives the reason and residual; this returns
        only its joints, or ``None`` when it fails. Warns once per process."""
        global _IKINE_WARNED
        if not _IKINE_WARNED:
            _IKINE_WARNED = True
            warnings.warn("DHRobot.ikine is deprecated: use ikine_nearest, which returns an IKSolution "
                          "(test .success, read .q and .reason)", DeprecationWarning, stacklevel=2)
        sol = self.ikine_nearest(base_T_flange, q_near)
        return sol.q if sol.success else None

    def to_rtb(self):
        """The same arm as a ``roboticstoolbox.DHRobot`` (the reference implementation)."""
        import roboticstoolbox as rtb

        links = [
            rtb.RevoluteDH(d=self.d[i], a=self.a[i], alpha=self.alpha[i], offset=self.offset[i], qlim=self.qlim[:, i])
            for i in range(6)
        ]
        return rtb.DHRobot(links, name=self.name)


def is_ur_type(alpha, a, d) -> bool:
    """True for Universal Robots' geometry: α = (π/2, 0, 0, π/2, −π/2, 0), a1 = a4 = a5 = a6 = 0, d2 = d3 = 0
    (joints 2, 3 and 4 parallel; the closed-form IK of :class:`URTypeRobot` applies)."""
    alpha, a, d = (np.asarray(x, dtype=float) for x in (alpha, a, d))
    return bool(np.allclose(alpha, [np.pi / 2, 0, 0, np.pi / 2, -np.pi / 2, 0])
                and np.allclose(a[[0, 3, 4, 5]], 0) and np.allclose(d[[1, 2]], 0))


class URTypeRobot(DHRobot):
    """A D-H arm of Universal Robots' geometry, with its closed-form IK.

    Joints 2, 3 and 4 are parallel, ``d2 = d3 = 0``, and the twists are
    ``α = (π/2, 0, 0, π/2, −π/2, 0)`` with ``a1 = a4 = a5 = a6 = 0``. Any such table (UR3,
    UR5e, UR10e, myCobot Pro 600, …) has up to eight IK branches in closed form (two
    shoulder, two wrist and two elbow choices), which :meth:`ikine_a` computes in a few
    microseconds. Parameters are those of :class:`DHRobot`; another geometry raises
    ``ValueError`` (use :class:`DHRobot`, whose IK is numerical).

    Examples
    --------
    A UR5e (Universal Robots' published D-H parameters) in six lines:

    >>> import math, numpy as np
    >>> pi = math.pi
    >>> ur5e = URTypeRobot("ur5e", alpha=[pi / 2, 0, 0, pi / 2, -pi / 2, 0],
    ...                    a=[0, -0.425, -0.3922, 0, 0, 0], d=[0.1625, 0, 0, 0.1333, 0.0997, 0.0996],
    ...                    offset=[0] * 6, qlim=[[-2 * pi] * 6, [2 * pi] * 6], qd_max=[pi] * 6)
    >>> q = np.array([0.3, -1.2, 1.4, -1.8, -1.5, 0.2])
    >>> sol = ur5e.ikine_a(ur5e.fkine(q), q)
    >>> sol.success, sol.solver, sol.branches, bool(np.allclose(sol.q, q))
    (True, 'closed-form', 8, True)
    """

    def __init__(self, name, alpha, a, d, offset, qlim, qd_max, description: str = "", home=None):
        super().__init__(name, alpha, a, d, offset, qlim, qd_max, description=description, home=home)
        if not is_ur_type(self.alpha, self.a, self.d):
            raise ValueError(
                f"{name}: the closed-form IK needs the UR geometry (joints 2, 3, 4 parallel: "
                "alpha = (π/2, 0, 0, π/2, −π/2, 0), a1 = a4 = a5 = a6 = 0, d2 = d3 = 0); "
                "use DHRobot for another geometry (numerical IK)"
            )

    def ikine_all(self, base_T_flange: np.ndarray, q_near: np.ndarray | None = None) -> np.ndarray:
        """Every closed-form IK branch (up to 8) inside the joint limits, shape (k, 6).

        Each branch is returned once, its joint angles wrapped (±2π) to the value inside
        the limits nearest ``q_near`` (zero when not given). At a wrist singularity (θ5 = 0)
        joint 6 is taken from ``q_near``. Next to a wrist or elbow singularity (|sin θ5| or
        1 − |cos θ3| below 1e-6), where the closed form loses digits, each branch is polished
        by Gauss-Newton steps and kept only if it then meets the pose within 1e-11. An
        unreachable pose gives an empty array.
        """
        q_near = np.zeros(6) if q_near is None else np.asarray(q_near, dtype=float)
        sols, ok = _kernels.ik_branches(self.dh_table, self.qlim, np.asarray(base_T_flange, dtype=float), q_near)
        return sols[ok]

    def ikine_a(self, base_T_flange: np.ndarray, q_near: np.ndarray) -> IKSolution:
        """Closed-form IK: the branch of :meth:`ikine_all` nearest ``q_near`` (Euclidean, rad).

        Parameters
        ----------
        base_T_flange : (4, 4) array
            Requested flange pose (m).
        q_near : (6,) array
            Joints to stay near (rad): the measured ones, at every control step.

        Returns
        -------
        IKSolution
            ``solver == "closed-form"``, ``branches`` the number inside the limits. When none
            is, ``q`` is NaN and ``reason`` is ``"outside joint limits"`` (a branch exists but
            leaves the limits), ``"wrist singular…"`` or ``"out of reach…"``.
        """
        q, code, n, rp, ro = _kernels.ik_solve(self.dh_table, self.qlim, np.asarray(base_T_flange, dtype=float),
                                               np.asarray(q_near, dtype=float))
        return IKSolution(q=q, success=code == _kernels.IK_SUCCESS, position_residual=rp, orientation_residual=ro,
                          reason=IK_REASONS[code], solver="closed-form", branches=n)

    def ikine_nearest(self, base_T_flange: np.ndarray, q_near: np.ndarray) -> IKSolution:
        """The arm's own IK: :meth:`ikine_a` (closed form)."""
        return self.ikine_a(base_T_flange, q_near)
