"""scopepilot: a robot arm holds the laparoscope and keeps the instruments in view.

Subpackages, one concern each (see ../shared/DESIGN.md §12):

- :mod:`scopepilot.camera`   pinhole intrinsics, projection, back-projection
- :mod:`scopepilot.robot`    D-H models, closed-form IK, the RCM map, backends, safety layer
- :mod:`scopepilot.control`  speed profiles, the space-vector law, depth control
- :mod:`scopepilot.sim`      scenarios, trajectories, the closed loop, metrics, figures
- :mod:`scopepilot.clinical` Table I, tip-position statistics, Appendix G parameter advice
- :mod:`scopepilot.vision`   tip detector, Algorithm B, fusion of tips
- :mod:`scopepilot.cli`      the ``scopepilot`` command

The Python API in one place (imported on first use, so ``import scopepilot`` stays light):
:class:`Pilot` (the control loop on your arm, :mod:`scopepilot.pilot`), :class:`PilotStep`,
and the types it takes: :class:`DHRobot`, :class:`URTypeRobot`, :class:`RcmGeometry`,
:class:`PinholeCamera`, :class:`SafetyLimits`, :class:`SimulatedRobot`. See ``examples/``.
"""

from __future__ import annotations

import importlib

__version__ = "0.1.0"

_LAZY = {
    "Pilot": "scopepilot.pilot",
    "PilotStep": "scopepilot.pilot",
    "DHRobot": "scopepilot.robot.dh",
    "URTypeRobot": "scopepilot.robot.dh",
    "RcmGeometry": "scopepilot.robot.rcm",
    "PinholeCamera": "scopepilot.camera.pinhole",
    "SafetyLimits": "scopepilot.robot.safety",
    "SimulatedRobot": "scopepilot.robot.simulated",
}

__all__ = sorted(_LAZY)


def __getattr__(name: str):
    if name in _LAZY:
        value = getattr(importlib.import_module(_LAZY[name]), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module 'scopepilot' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(list(globals()) + list(_LAZY))
