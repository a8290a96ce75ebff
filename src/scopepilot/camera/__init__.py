"""Camera models. :class:`PinholeCamera` is the laparoscope's ideal pinhole model."""

from scopepilot.camera.pinhole import PinholeCamera

__all__ = ["PinholeCamera"]
