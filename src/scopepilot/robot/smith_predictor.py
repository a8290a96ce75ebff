"""Where the joints will be when a new command takes effect: a Smith predictor of a speed-commanded arm.

A real controller applies a joint-velocity command ``L`` seconds after it arrives (the
command latency), ramps each joint's speed towards it at a bounded acceleration, and holds it
until the next command. Planning from the measured joints alone re-commands what is already on
its way and pumps the RCM error up to the alarm. The predictor integrates the commands in
flight through a model of that controller, from the newest sample to the moment the command
now planned takes effect::

    q_pred = q(t_s) + ∫_{t_s}^{t_now + L} q̇_model(t) dt,     q̇_model(t_s) = q̇(t_s) measured

where ``q̇_model`` ramps towards each command from its effect time ``t_send + L`` on, the
leading joint at ``a`` and the others scaled so that all arrive together (UR's ``speedj``).
Each command is held for the time that really passed until the next one (a loaded host
skips periods: the speed then runs longer than one period), measured on the loop's clock.

Examples
--------
>>> import numpy as np
>>> p = SmithPredictor(latency_s=0.004, acceleration=10.0)
>>> p.sent(0.0, np.array([0.1, 0, 0, 0, 0, 0]))       # 0.1 rad/s on joint 1, effective at 4 ms
>>> q, qd = p.predict(0.002, np.zeros(6), np.zeros(6), t_until=0.026)
>>> round(float(q[0]), 6), float(qd[0])            # a 10 ms ramp (0.5 mrad), then 12 ms at 0.1 rad/s
(0.0017, 0.1)
>>> q, qd = p.predict(0.002, np.zeros(6), np.zeros(6), t_until=0.009)
>>> round(float(q[0]), 6), round(float(qd[0]), 6)   # half-way up the ramp
(0.000125, 0.05)
"""

from __future__ import annotations

from collections import deque

import numpy as np


class SmithPredictor:
    """The commands in flight and the controller's response to them (see the module docstring).

    Parameters
    ----------
    latency_s : float
        From a command sent to its effect on the joints (s).
    acceleration : float, optional
        The controller's ramp: the leading joint's acceleration (rad/s²) towards a new
        speed. ``None``: speeds change at once.
    """

    def __init__(self, latency_s: float, acceleration: float | None = None) -> None:
        if not latency_s >= 0.0:
            raise ValueError(f"latency_s must be >= 0 s, got {latency_s!r}")
        if acceleration is not None and not acceleration > 0.0:
            raise ValueError(f"acceleration must be > 0 rad/s² (or None: instant), got {acceleration!r}")
        self.latency_s = float(latency_s)
        self.acceleration = None if acceleration is None else float(acceleration)
        self._commands: deque = deque()  # (effect time s, q̇ rad/s), oldest first

    def sent(self, t: float, qd: np.ndarray) -> None:
        """A command ``qd`` (rad/s) sent at ``t`` (s, the loop's clock)."""
        self._commands.append((float(t) + self.latency_s, np.array(qd, dtype=float)))

    def forget(self) -> None:
        """Nothing is known to be in flight (a period without a command: held, refused, stopped)."""
        self._commands.clear()

    @property
    def in_flight(self) -> int:
        """Commands kept: those not yet effective at the last prediction, and the one the arm ramps to."""
        return len(self._commands)

    def predict(self, t_sample: float, q: np.ndarray, qd: np.ndarray | None,
                t_until: float) -> tuple[np.ndarray, np.ndarray]:
        """The joints (rad) and joint speeds (rad/s) at ``t_until`` (s), from the sample ``(q, qd)``
        (rad, rad/s) taken at ``t_sample`` (s).

        ``qd=None`` (a sample without speeds): the arm is taken to move at the newest
        effective command's speed, at rest before any.
        """
        q = np.asarray(q, dtype=float)
        # the command the arm ramps towards at the sample: the newest one already effective
        while len(self._commands) > 1 and self._commands[1][0] <= t_sample:
            self._commands.popleft()
        if not self._commands:
            return q.copy(), (np.zeros(6) if qd is None else np.asarray(qd, dtype=float).copy())
        t_first, first = self._commands[0]
        effective = t_first <= t_sample
        if qd is None:
            v = first.copy() if effective else np.zeros(6)
        else:
            v = np.asarray(qd, dtype=float).copy()
        target = first if effective else v.copy()  # before the first effect, the arm keeps its speed
        t = t_sample
        dq = np.zeros(6)
        for t_effect, qd_cmd in self._commands:
            if t_effect > t_sample:
                if t_effect >= t_until:
                    break
                step, v = self._ramp(v, target, t_effect - t)
                dq += step
                t = t_effect
            target = qd_cmd
        step, v = self._ramp(v, target, t_until - t)
        return q + dq + step, v

    def _ramp(self, v: np.ndarray, target: np.ndarray, h: float) -> tuple[np.ndarray, np.ndarray]:
        """Displacement (rad) and end speed (rad/s) over ``h`` s ramping from ``v`` towards ``target``."""
        if h <= 0.0:
            return np.zeros(6), v
        dv = target - v
        lead = float(np.max(np.abs(dv)))
        if self.acceleration is None or lead == 0.0:
            return target * h, target.copy()
        t_ramp = lead / self.acceleration
        if t_ramp >= h:
            v_end = v + dv * (h / t_ramp)
            return 0.5 * (v + v_end) * h, v_end
        return 0.5 * (v + target) * t_ramp + target * (h - t_ramp), target.copy()


__all__ = ["SmithPredictor"]
