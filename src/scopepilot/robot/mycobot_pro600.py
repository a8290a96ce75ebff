"""Elephant Robotics myCobot Pro 600 (seed 000 Appendix D.1), DESIGN.md §3."""

from __future__ import annotations

import math

from scopepilot.robot.dh import DHRobot


class MyCobotPro600(DHRobot):
    """The 6-DOF arm of seed 000's AEHR, D-H table of Appendix D.1 (mm converted to m).

    ========  =========  ========  =========  ===========
    link      α (rad)    a (m)     d (m)      offset (rad)
    ========  =========  ========  =========  ===========
    1         π/2        0         0.19934    −π
    2         0          −0.250    0          0
    3         0          −0.250    0          0
    4         π/2        0         0.10910    0
    5         −π/2       0         0.10800    0
    6         0          0         0.07586    0
    ========  =========  ========  =========  ===========

    Seed 000 names no robot; outside sources match this table to the myCobot Pro
    600/630. Joint limits are the vendor's (J1 ±180°, J2 −270…90°, J3 ±150°,
    J4 −260…80°, J5 ±168°, J6 ±174°), unverified on an arm: whether the vendor's
    zero matches the D-H zero must be checked on the real robot. The vendor gives
    no joint speed limit in the sources: 180°/s on every joint is assumed here.
    """

    def __init__(self) -> None:
        pi = math.pi
        deg = pi / 180.0
        super().__init__(
            name="mycobot_pro600",
            alpha=[pi / 2, 0, 0, pi / 2, -pi / 2, 0],
            a=[0, -0.250, -0.250, 0, 0, 0],
            d=[0.19934, 0, 0, 0.10910, 0.10800, 0.07586],
            offset=[-pi, 0, 0, 0, 0, 0],
            qlim=[
                [-180 * deg, -270 * deg, -150 * deg, -260 * deg, -168 * deg, -174 * deg],
                [180 * deg, 90 * deg, 150 * deg, 80 * deg, 168 * deg, 174 * deg],
            ],
            qd_max=[pi] * 6,
            home=[0, -pi / 2, pi / 2, -pi / 2, -pi / 2, 0],
            description="Elephant Robotics myCobot Pro 600 (seed 000, Appendix D.1)",
        )
