"""What the control loop tells the safety supervisor once per period.

Plain frozen records, filled by the loop from the backend's ``read_state()``, the
watchdog, the safety layer's RCM check, perception and the operator's input. The
supervisor reads nothing else: it keeps no clock and no device, so every transition can
be replayed from a log of these records.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from scopepilot.runtime.jog import JogCommand


@dataclass(frozen=True)
class BackendStatus:
    """The arm's status flags this period (``RobotBackend.read_state()``).

    Parameters
    ----------
    connected : bool
        The backend answers (a UR's RTDE link, the myCobot's socket).
    protective_stop : bool
        The arm's controller has stopped it (collision, limit): a fault.
    emergency_stop : bool
        The hardware e-stop is pressed: a fault.
    program_running : bool
        The arm's controller runs the program that takes our commands (a UR's External
        Control); its stopping while we command is a fault, and it must run to enable.
    error : bool
        The backend raised this period (reading its state or sending a command failed).
    """

    connected: bool
    protective_stop: bool
    emergency_stop: bool
    program_running: bool
    error: bool

    @classmethod
    def healthy(cls) -> "BackendStatus":
        """A connected arm with its program running and no stop or error."""
        return cls(connected=True, protective_stop=False, emergency_stop=False, program_running=True, error=False)


@dataclass(frozen=True)
class OperatorCommands:
    """The operator's commands that arrived this period (console buttons, pedal edges).

    Parameters
    ----------
    enable : bool
        Ask for motion (DISABLED → ENABLED) or to resume tracking after a hold or a jog.
    hold : bool
        Stop tracking, stay enabled (→ ENABLED, tracking paused until ``enable``).
    reset : bool
        Clear a latched FAULT (→ DISABLED, never straight back to motion).
    stop : bool
        Software stop (→ DISABLED). Not an e-stop: it goes through this software.
    take_over : bool
        The operator positions the scope by hand (→ MANUAL: nothing commanded).
    hand_back : bool
        The operator hands the scope back (MANUAL → ENABLED, or DISABLED without enable).
    jog : JogCommand or None
        The manual move held now (pedal keys or console); ``None`` when none.
    """

    enable: bool = False
    hold: bool = False
    reset: bool = False
    stop: bool = False
    take_over: bool = False
    hand_back: bool = False
    jog: JogCommand | None = None


@dataclass(frozen=True)
class SupervisorInputs:
    """Everything the supervisor weighs in one control period.

    Parameters
    ----------
    enabled : bool
        Every *required* enable source is active now (``EnableSet.active(now)``).
    frame_age_s : float
        ``now`` minus the capture time of the newest frame (s); ``inf`` before the first.
        NaN reads as stale.
    tips_age_s : float
        ``now`` minus the capture time of the last frame in which tips were detected
        (held tips do not count) (s); ``inf`` when never. NaN reads as lost.
    perception_error : bool
        Perception failed on the newest frame (detector exception, dead worker).
    backend : BackendStatus
        The arm's status flags.
    watchdog_missed : bool
        The backend's watchdog was not kicked in time (the loop overran, or the arm says so).
    rcm_alarm : bool
        The measured RCM error exceeds ``safety.rcm_alarm``.
    commands : OperatorCommands
        The operator's commands this period.
    """

    enabled: bool
    frame_age_s: float
    tips_age_s: float
    perception_error: bool
    backend: BackendStatus
    watchdog_missed: bool
    rcm_alarm: bool
    commands: OperatorCommands = field(default_factory=OperatorCommands)


__all__ = ["BackendStatus", "OperatorCommands", "SupervisorInputs"]
