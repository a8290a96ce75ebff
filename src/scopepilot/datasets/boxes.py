"""Boxes made to fit their frame: clipped to the image, zero-area ones dropped (both counted).

Annotators drag boxes past the image edge (m2cai16 holds corners at −1 and beyond the
width): such a box is clipped to ``[0, width] × [0, height]`` (px) and counted, so that the
normalised YOLO row stays in 0…1 as Ultralytics requires. A box of zero width or height —
drawn so, or wholly outside the frame once clipped — has no pixels to learn from; it is
dropped and counted as ``degenerate`` rather than refused, since one such click should not
stop an import of thousands of frames. NaN and swapped corners are refused earlier
(:func:`~scopepilot.datasets.records.make_box`): they mean a corrupt file, not a sloppy click.
"""

from __future__ import annotations

from dataclasses import replace

from scopepilot.datasets.records import Box


def _clamp(v: float, hi: float) -> float:
    return min(max(v, 0.0), hi)


def clip_box(box: Box, width: int, height: int) -> tuple[Box | None, bool]:
    """``box`` clipped to a ``width`` × ``height`` (px) frame.

    Returns
    -------
    (Box or None, bool)
        The clipped box (None when it has no area left) and whether clipping changed it.
    """
    clipped = replace(box, x0=_clamp(box.x0, width), y0=_clamp(box.y0, height),
                      x1=_clamp(box.x1, width), y1=_clamp(box.y1, height))
    changed = clipped != box
    return (clipped if clipped.area > 0.0 else None), changed
