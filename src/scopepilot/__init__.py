"""scopepilot: a robot arm holds the laparoscope and keeps the instruments in view.

Subpackages, one concern each (see ../shared/DESIGN.md §12):

- :mod:`scopepilot.camera`   pinhole intrinsics, projection, back-projection
- :mod:`scopepilot.robot`    D-H models, closed-form IK, the RCM map, backends, safety layer
- :mod:`scopepilot.control`  speed profiles, the space-vector law, depth control
- :mod:`scopepilot.sim`      scenarios, trajectories, the closed loop, metrics, figures
- :mod:`scopepilot.clinical` Table I, tip-position statistics, Appendix G parameter advice
- :mod:`scopepilot.vision`   tip detector, Algorithm B, fusion of tips
- :mod:`scopepilot.cli`      the ``scopepilot`` command
"""

__version__ = "0.1.0"
