"""Compiled kinematics kernels: D-H forward kinematics, Jacobian, closed-form UR-type IK, LM IK.

Written as plain loops over floats so that numba compiles them (``njit``); without
numba the same functions run as ordinary Python, slower but identical. The control
loop runs at 500 Hz on a real arm, which is why these are compiled.

``dh`` is the packed table of :class:`scopepilot.robot.dh.DHRobot`: rows α, a, d, offset.
The IK kernels return a status code; :class:`scopepilot.robot.dh.IKSolution` names it.
"""

from __future__ import annotations

import math

import numpy as np

try:  # numba is a dependency; the fallback keeps the package importable without it.
    from numba import njit
except ImportError:  # pragma: no cover - exercised only without numba

    def njit(*args, **kwargs):
        if args and callable(args[0]):
            return args[0]
        return lambda f: f


TWO_PI = 2.0 * math.pi


@njit(cache=True)
def _link(alpha, a, d, theta, out):
    ct, st = math.cos(theta), math.sin(theta)
    ca, sa = math.cos(alpha), math.sin(alpha)
    out[0, 0] = ct
    out[0, 1] = -st * ca
    out[0, 2] = st * sa
    out[0, 3] = a * ct
    out[1, 0] = st
    out[1, 1] = ct * ca
    out[1, 2] = -ct * sa
    out[1, 3] = a * st
    out[2, 0] = 0.0
    out[2, 1] = sa
    out[2, 2] = ca
    out[2, 3] = d
    out[3, 0] = 0.0
    out[3, 1] = 0.0
    out[3, 2] = 0.0
    out[3, 3] = 1.0


@njit(cache=True)
def _mul(A, B, out):
    """out = A·B for 4×4 rigid transforms (last row 0 0 0 1); out may not alias A or B."""
    for r in range(3):
        a0, a1, a2, a3 = A[r, 0], A[r, 1], A[r, 2], A[r, 3]
        for c in range(4):
            out[r, c] = a0 * B[0, c] + a1 * B[1, c] + a2 * B[2, c]
        out[r, 3] += a3
    out[3, 0] = 0.0
    out[3, 1] = 0.0
    out[3, 2] = 0.0
    out[3, 3] = 1.0


@njit(cache=True)
def fkine_all(dh, q):
    """Frames 0…6 in the base frame, (7, 4, 4)."""
    out = np.zeros((7, 4, 4))
    for k in range(4):
        out[0, k, k] = 1.0
    A = np.empty((4, 4))
    for i in range(6):
        _link(dh[0, i], dh[1, i], dh[2, i], q[i] + dh[3, i], A)
        _mul(out[i], A, out[i + 1])
    return out


@njit(cache=True)
def fkine(dh, q):
    """Flange pose base_T_6 (4, 4)."""
    T = np.eye(4)
    A = np.empty((4, 4))
    tmp = np.empty((4, 4))
    for i in range(6):
        _link(dh[0, i], dh[1, i], dh[2, i], q[i] + dh[3, i], A)
        _mul(T, A, tmp)
        T[:, :] = tmp
    return T


@njit(cache=True)
def jacobian(dh, q):
    """Geometric Jacobian of frame 6 in the base frame, rows [v; ω]."""
    F = fkine_all(dh, q)
    J = np.zeros((6, 6))
    o6 = F[6, :3, 3]
    for i in range(6):
        z = F[i, :3, 2]
        r = o6 - F[i, :3, 3]
        J[0, i] = z[1] * r[2] - z[2] * r[1]
        J[1, i] = z[2] * r[0] - z[0] * r[2]
        J[2, i] = z[0] * r[1] - z[1] * r[0]
        J[3, i] = z[0]
        J[4, i] = z[1]
        J[5, i] = z[2]
    return J


@njit(cache=True)
def _inv_link(alpha, a, d, theta, out):
    """Inverse of one D-H link transform: ``[Rᵀ, −Rᵀp]`` of a rigid transform."""
    ct, st = math.cos(theta), math.sin(theta)
    ca, sa = math.cos(alpha), math.sin(alpha)
    # Rows of Rᵀ are the columns of R = [[ct, −st·ca, st·sa], [st, ct·ca, −ct·sa], [0, sa, ca]].
    out[0, 0] = ct
    out[0, 1] = st
    out[0, 2] = 0.0
    out[1, 0] = -st * ca
    out[1, 1] = ct * ca
    out[1, 2] = sa
    out[2, 0] = st * sa
    out[2, 1] = -ct * sa
    out[2, 2] = ca
    # p = (a·ct, a·st, d)
    out[0, 3] = -a
    out[1, 3] = -d * sa
    out[2, 3] = -d * ca
    out[3, 0] = 0.0
    out[3, 1] = 0.0
    out[3, 2] = 0.0
    out[3, 3] = 1.0


#: how far beyond a joint limit (rad) a closed-form value still counts as on the limit (see _wrap_near)
LIMIT_SLACK = 1e-9


@njit(cache=True)
def _wrap_near(q, ref, lo, hi):
    """The value q + 2πk inside [lo, hi] nearest ref; NaN when none is inside.

    A value up to ``LIMIT_SLACK`` beyond a limit counts as on it (and is clamped to it): near the
    wrist singularity θ6 carries ≈ 2e-16 / |s5| rad of rounding noise (3e-12 rad at |s5| = 6e-5), so
    a pose reached with a joint exactly at its limit would otherwise be declared out of limits."""
    best = math.nan
    best_dist = math.inf
    base = q + TWO_PI * round((ref - q) / TWO_PI)
    for k in range(-2, 3):
        c = base + TWO_PI * k
        if lo - LIMIT_SLACK <= c <= hi + LIMIT_SLACK:
            dist = abs(c - ref)
            if dist < best_dist:
                best_dist = dist
                best = min(hi, max(lo, c))
    return best


@njit(cache=True)
def pose_error(dh, q, T):
    """Residual [p_T − p(q); ½ Σ_c r_c(q) × r_c(T)] of the flange pose (m, rad), (6,)."""
    F = fkine(dh, q)
    e = np.zeros(6)
    for r in range(3):
        e[r] = T[r, 3] - F[r, 3]
    for c in range(3):
        a0, a1, a2 = F[0, c], F[1, c], F[2, c]
        b0, b1, b2 = T[0, c], T[1, c], T[2, c]
        e[3] += 0.5 * (a1 * b2 - a2 * b1)
        e[4] += 0.5 * (a2 * b0 - a0 * b2)
        e[5] += 0.5 * (a0 * b1 - a1 * b0)
    return e


@njit(cache=True)
def _polish(dh, T, q):
    """A few Gauss-Newton steps on the pose (least squares, for a rank-deficient Jacobian);
    returns the largest residual left (m or rad). Used next to singularities only, where
    the closed form loses digits."""
    worst = math.inf
    for step in range(5):
        e = pose_error(dh, q, T)
        worst = np.max(np.abs(e))
        if worst < 1e-13 or step == 4:
            break
        dq = np.linalg.lstsq(jacobian(dh, q), e, 1e-9)[0]
        for j in range(6):
            q[j] += dq[j]
    return worst


#: |s5| below which the wrist counts as near singular, and elbow slack |c3| − 1 up to which a
#: branch is polished (:func:`_polish`) and kept if the pose is then met within IK_TOL
NEAR_SINGULAR = 1e-6
ELBOW_SLACK = 1e-6
IK_TOL = 1e-11


#: why a closed-form branch failed (the ``status`` of :func:`_ik_branches`)
BRANCH_OK = 0
BRANCH_SHOULDER = 1  # the wrist centre lies inside the cylinder of radius |d4| about joint 1: out of reach
BRANCH_ELBOW = 2  # the elbow cannot span the distance (|cos θ3| > 1): out of reach
BRANCH_WRIST_SINGULAR = 3  # next to θ5 = 0 the polished branch still misses the pose
BRANCH_ELBOW_STRETCHED = 4  # next to a stretched elbow the polished branch still misses the pose
BRANCH_LIMITS = 5  # the branch exists but a joint lies outside its limits


@njit(cache=True)
def _ik_branches(dh, qlim, T, q_near, status):
    """All 8 closed-form branches for a UR-type arm; returns (sols (8, 6), valid (8,)).

    ``status`` (8,) receives why each branch failed (``BRANCH_*``; 0 when valid)."""
    d1 = dh[2, 0]
    a2 = dh[1, 1]
    a3 = dh[1, 2]
    d4 = dh[2, 3]
    d6 = dh[2, 5]
    sols = np.zeros((8, 6))
    ok = np.zeros(8, dtype=np.bool_)
    px, py = T[0, 3], T[1, 3]
    # Wrist centre (origin of frame 5): back off d6 along the flange z axis.
    wx = px - d6 * T[0, 2]
    wy = py - d6 * T[1, 2]
    rho = math.hypot(wx, wy)
    if rho < abs(d4) or rho == 0.0:
        for k in range(8):
            status[k] = BRANCH_SHOULDER
        return sols, ok
    psi = math.atan2(wy, wx)
    phi = math.asin(d4 / rho)
    work = np.empty((6, 4, 4))  # one allocation for every scratch matrix
    Ainv1, Ainv5, Ainv6, M1, M2, T14 = work[0], work[1], work[2], work[3], work[4], work[5]
    theta = np.empty(6)
    k = 0
    for i1 in range(2):
        t1 = psi + phi if i1 == 0 else psi + math.pi - phi
        s1, c1 = math.sin(t1), math.cos(t1)
        _inv_link(dh[0, 0], dh[1, 0], d1, t1, Ainv1)
        _mul(Ainv1, T, M1)  # shared by the four branches of this shoulder
        # z1ᵀ·R06 = [s5 c6, −s5 s6, c5]. θ1 put the wrist centre at p05·z1 = d4, so this c5 equals the
        # positional (p06·z1 − d4)/d6; atan2 keeps θ5 accurate near the wrist singularity, where acos is not.
        r0 = s1 * T[0, 0] - c1 * T[1, 0]
        r1 = s1 * T[0, 1] - c1 * T[1, 1]
        c5 = s1 * T[0, 2] - c1 * T[1, 2]
        s5_abs = math.hypot(r0, r1)
        for i5 in range(2):
            sign = 1.0 if i5 == 0 else -1.0
            t5 = math.atan2(sign * s5_abs, c5)
            # wrist singular: θ6 free, keep the current one. Below |s5| ≈ 1e-9 the atan2 below
            # reads θ6 from rounding noise (≈ 2e-16 / |s5| rad: 2e-6 rad at |s5| = 1e-10), enough
            # to push the elbow's c3 past its slack; keeping θ6 costs at most 2·|s5| rad there.
            if s5_abs < 1e-9:
                t6 = q_near[5] + dh[3, 5]
            else:
                t6 = math.atan2(-sign * r1, sign * r0)
            _inv_link(dh[0, 4], dh[1, 4], dh[2, 4], t5, Ainv5)
            _inv_link(dh[0, 5], dh[1, 5], d6, t6, Ainv6)
            _mul(M1, Ainv6, M2)
            _mul(M2, Ainv5, T14)
            x, y = T14[0, 3], T14[1, 3]
            c3 = (x * x + y * y - a2 * a2 - a3 * a3) / (2.0 * a2 * a3)
            t234 = math.atan2(T14[1, 0], T14[0, 0])
            # next to a wrist or elbow singularity rounding noise in θ6 or c3 moves the elbow by
            # ~1e-8 m (a stretched elbow then looks out of reach): solve, then polish
            near = s5_abs < NEAR_SINGULAR or abs(c3) > 1.0 - NEAR_SINGULAR
            for i3 in range(2):
                if abs(c3) > 1.0 + (ELBOW_SLACK if near else 1e-7):  # a little slack for a stretched elbow
                    status[k] = BRANCH_ELBOW
                    k += 1
                    continue
                cc3 = min(1.0, max(-1.0, c3))
                t3 = math.acos(cc3) if i3 == 0 else -math.acos(cc3)
                t2 = math.atan2(y, x) - math.atan2(a3 * math.sin(t3), a2 + a3 * math.cos(t3))
                t4 = t234 - t2 - t3
                theta[0] = t1
                theta[1] = t2
                theta[2] = t3
                theta[3] = t4
                theta[4] = t5
                theta[5] = t6
                for j in range(6):
                    theta[j] -= dh[3, j]  # joint values from here on
                good = not near or _polish(dh, T, theta) < IK_TOL
                if not good:
                    status[k] = BRANCH_WRIST_SINGULAR if s5_abs < NEAR_SINGULAR else BRANCH_ELBOW_STRETCHED
                for j in range(6):
                    if not good:
                        break
                    qj = _wrap_near(theta[j], q_near[j], qlim[0, j], qlim[1, j])
                    if math.isnan(qj):
                        good = False
                        status[k] = BRANCH_LIMITS
                        break
                    sols[k, j] = qj
                ok[k] = good
                k += 1
    return sols, ok


@njit(cache=True)
def ik_branches(dh, qlim, T, q_near):
    """All 8 closed-form branches for a UR-type arm; returns (sols (8, 6), valid (8,))."""
    return _ik_branches(dh, qlim, T, q_near, np.zeros(8, dtype=np.int64))


@njit(cache=True)
def ik_nearest(dh, qlim, T, q_near):
    """The branch nearest q_near (Euclidean in joint space); returns (q, found)."""
    sols, ok = ik_branches(dh, qlim, T, q_near)
    best, _ = _nearest_branch(sols, ok, q_near)
    if best < 0:
        return sols[0], False
    return sols[best], True


@njit(cache=True)
def _nearest_branch(sols, ok, q_near):
    """``(index, valid branches)`` of the valid branch nearest ``q_near`` (Euclidean); index −1 when none."""
    best = -1
    best_dist = math.inf
    n_valid = 0
    for k in range(8):
        if ok[k]:
            n_valid += 1
            dist = 0.0
            for j in range(6):
                dist += (sols[k, j] - q_near[j]) ** 2
            if dist < best_dist:
                best_dist = dist
                best = k
    return best, n_valid


#: why an IK solve failed (the ``code`` of :func:`ik_solve` and :func:`ik_lm`); 0 is success
IK_SUCCESS = 0
IK_OUT_OF_REACH = 1
IK_JOINT_LIMITS = 2
IK_WRIST_SINGULAR = 3
IK_ELBOW_STRETCHED = 4
IK_NOT_FINITE = 5
IK_NO_CONVERGENCE = 6


@njit(cache=True)
def pose_residual(dh, q, T):
    """``(position, orientation)`` residual of the flange pose at ``q`` against ``T``: the distance
    between the origins (m) and the angle of the rotation between the two frames (rad)."""
    F = fkine(dh, q)
    dx, dy, dz = T[0, 3] - F[0, 3], T[1, 3] - F[1, 3], T[2, 3] - F[2, 3]
    # E = Fᵀ·T: angle = atan2(‖vee(E − Eᵀ)‖/2, (tr E − 1)/2), accurate for small and large angles
    tr = 0.0
    for c in range(3):
        tr += F[0, c] * T[0, c] + F[1, c] * T[1, c] + F[2, c] * T[2, c]
    e01 = F[0, 0] * T[0, 1] + F[1, 0] * T[1, 1] + F[2, 0] * T[2, 1]
    e10 = F[0, 1] * T[0, 0] + F[1, 1] * T[1, 0] + F[2, 1] * T[2, 0]
    e02 = F[0, 0] * T[0, 2] + F[1, 0] * T[1, 2] + F[2, 0] * T[2, 2]
    e20 = F[0, 2] * T[0, 0] + F[1, 2] * T[1, 0] + F[2, 2] * T[2, 0]
    e12 = F[0, 1] * T[0, 2] + F[1, 1] * T[1, 2] + F[2, 1] * T[2, 2]
    e21 = F[0, 2] * T[0, 1] + F[1, 2] * T[1, 1] + F[2, 2] * T[2, 1]
    s = 0.5 * math.sqrt((e21 - e12) ** 2 + (e02 - e20) ** 2 + (e10 - e01) ** 2)
    return math.sqrt(dx * dx + dy * dy + dz * dz), math.atan2(s, 0.5 * (tr - 1.0))


@njit(cache=True)
def _finite_pose(T):
    for r in range(4):
        for c in range(4):
            if not math.isfinite(T[r, c]):
                return False
    return True


@njit(cache=True)
def ik_solve(dh, qlim, T, q_near):
    """The closed-form branch nearest ``q_near`` (as :func:`ik_nearest`), and why none was found.

    Returns ``(q, code, n_valid, position_residual, orientation_residual)``: ``code`` is
    ``IK_SUCCESS`` or the most specific failure (joint limits, then a singular branch whose
    polish missed the pose, then out of reach); ``q`` is NaN on failure.
    """
    nan_q = np.full(6, np.nan)
    if not _finite_pose(T):
        return nan_q, IK_NOT_FINITE, 0, math.nan, math.nan
    status = np.zeros(8, dtype=np.int64)
    sols, ok = _ik_branches(dh, qlim, T, q_near, status)
    best, n_valid = _nearest_branch(sols, ok, q_near)
    if best < 0:
        code = IK_OUT_OF_REACH
        for k in range(8):
            if status[k] == BRANCH_LIMITS:
                code = IK_JOINT_LIMITS
        if code != IK_JOINT_LIMITS:
            for k in range(8):
                if status[k] == BRANCH_WRIST_SINGULAR:
                    code = IK_WRIST_SINGULAR
                elif status[k] == BRANCH_ELBOW_STRETCHED and code == IK_OUT_OF_REACH:
                    code = IK_ELBOW_STRETCHED
        return nan_q, code, 0, math.nan, math.nan
    q = sols[best].copy()
    rp, ro = pose_residual(dh, q, T)
    return q, IK_SUCCESS, n_valid, rp, ro


@njit(cache=True)
def ik_lm(dh, qlim, T, q0, tol, max_iter):
    """Levenberg–Marquardt IK for any 6-joint D-H arm, started from ``q0``.

    Damping ``λ = E + 1e-12`` with ``E = ½‖e‖²`` of the pose error ``e`` of :func:`pose_error`
    (Sugihara's choice: Gauss–Newton near the solution, gradient-like far from it); a step
    is kept only if it lowers ``E`` (else ``λ`` grows tenfold). Converged when every
    component of ``e`` is below ``tol`` (m, rad). Returns ``(q, code, iterations,
    position_residual, orientation_residual)``; on success ``q`` is wrapped by 2π towards
    ``q0`` inside the limits, on failure it is the last iterate.
    """
    q = q0.copy()
    if not _finite_pose(T):
        return q, IK_NOT_FINITE, 0, math.nan, math.nan
    e = pose_error(dh, q, T)
    E = 0.5 * float(e @ e)
    it = 0
    converged = np.max(np.abs(e)) < tol
    A = np.empty((6, 6))
    while not converged and it < max_iter:
        it += 1
        J = jacobian(dh, q)
        g = J.T @ e
        JtJ = J.T @ J
        lam = E + 1e-12
        stepped = False
        for _ in range(30):
            A[:, :] = JtJ
            for j in range(6):
                A[j, j] += lam
            q_new = q + np.linalg.solve(A, g)
            e_new = pose_error(dh, q_new, T)
            E_new = 0.5 * float(e_new @ e_new)
            if E_new < E:
                q, e, E = q_new, e_new, E_new
                stepped = True
                break
            lam *= 10.0
        if not stepped:
            break  # no step lowers the error: a local minimum (out of reach)
        converged = np.max(np.abs(e)) < tol
    rp, ro = pose_residual(dh, q, T)
    if not converged:
        return q, IK_NO_CONVERGENCE, it, rp, ro
    out = np.empty(6)
    for j in range(6):
        qj = _wrap_near(q[j], q0[j], qlim[0, j], qlim[1, j])
        if math.isnan(qj):
            return q, IK_JOINT_LIMITS, it, rp, ro
        out[j] = qj
    return out, IK_SUCCESS, it, rp, ro


@njit(cache=True)
def within_limits(qlim, q, tol):
    """True when every q_i lies in [qlim[0, i] − tol, qlim[1, i] + tol]."""
    for i in range(q.shape[0]):
        if q[i] < qlim[0, i] - tol or q[i] > qlim[1, i] + tol:
            return False
    return True


@njit(cache=True)
def speed_ratio(q, q_now, qd_limit, dt):
    """max_i |q_i − q_now,i| / (q̇_limit,i · dt): above 1 the step is too fast."""
    worst = 0.0
    for i in range(q.shape[0]):
        r = abs(q[i] - q_now[i]) / (qd_limit[i] * dt)
        if r > worst:
            worst = r
    return worst
