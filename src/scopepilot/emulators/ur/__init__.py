"""A UR controller emulator on a loopback address: RTDE, ur-rtde's control script, the dashboard.

The real client library (ur-rtde's ``RTDEControlInterface``, ``RTDEReceiveInterface``,
``DashboardClient``) runs against it unchanged. One module per concern:

- :mod:`.rtde_codec` — the RTDE wire format (packages, variable types, packing);
- :mod:`.rtde_server` — port 30004: negotiation, recipes, start/pause, data both ways;
- :mod:`.control_script` — the uploaded control script's register protocol;
- :mod:`.script_server` — ports 30002/30003: the script upload;
- :mod:`.dashboard` — port 29999;
- :mod:`.primary_server` — port 30001: the kinematics info (the factory calibration);
- :mod:`.arm` — the arm, acceleration-limited with a command latency;
- :mod:`.controller` — the controller's cycle, safety system, program state, watchdog;
- :mod:`.faults` — fault injection; :mod:`.emulator` — one emulator, all of it together.
"""

from scopepilot.emulators.ur.emulator import UREmulator
from scopepilot.emulators.ur.faults import URFaults

__all__ = ["UREmulator", "URFaults"]
