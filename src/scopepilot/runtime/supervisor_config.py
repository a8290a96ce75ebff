"""The thresholds of the safety supervisor (a setup file's ``supervisor:`` section)."""

from __future__ import annotations

from pydantic import Field, model_validator

from scopepilot.config import ConfigModel, Seconds


class SupervisorConfig(ConfigModel):
    """When tracking holds and when it gives up (s, on the control loop's monotonic clock).

    Parameters
    ----------
    stale_frame_s : float
        TRACKING holds once the newest frame's capture is *older* than this: a stalled
        camera, dropped frames and a latency spike all end here.
    lost_tips_hold_s : float
        TRACKING holds once no tip has been detected for this long, counted from the
        capture of the last frame with a detection (a tip that
        :mod:`scopepilot.vision.tip_tracks` only holds between frames is not a detection;
        keep this longer than that hold, 0.3 s by default).
    lost_tips_disable_s : float
        HOLDING (or TRACKING) returns to DISABLED once the loss (the older of the frame's
        age and the tips' age) has lasted this long; longer than the two above.

    Examples
    --------
    >>> SupervisorConfig(stale_frame_s=0.2, lost_tips_hold_s=0.5, lost_tips_disable_s=5.0).lost_tips_hold_s
    0.5
    """

    stale_frame_s: Seconds = Field(0.2, gt=0, description="a frame older than this is stale (s)")
    lost_tips_hold_s: Seconds = Field(0.5, gt=0, description="hold after no tips for this long (s)")
    lost_tips_disable_s: Seconds = Field(5.0, gt=0, description="disable after a loss this long (s)")

    @model_validator(mode="after")
    def _disable_after_hold(self) -> "SupervisorConfig":
        longest = max(self.stale_frame_s, self.lost_tips_hold_s)
        if not self.lost_tips_disable_s > longest:
            raise ValueError(f"lost_tips_disable_s ({self.lost_tips_disable_s}) must be longer than stale_frame_s "
                             f"and lost_tips_hold_s ({longest}): a loss holds before it disables")
        return self


__all__ = ["SupervisorConfig"]
