"""Per-case figures like seed 001's Fig. 1 / Fig. 2: tip-position heat map and distance histogram."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")  # files only; no display on servers or CI
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from scopepilot.clinical.statistics import CASES, PooledTips, case_mask  # noqa: E402
from scopepilot.outputs import atomic_path  # noqa: E402

CASE_SLUGS = {None: "cumulative", 1: "1-instrument", 2: "2-instruments",
              3: "3-instruments", 4: "4-instruments"}
HEATMAP_BINS = 48
"""Bins along the image width for the heat map (the height gets the same bin size)."""


def write_case_figures(tips: PooledTips, out_dir: Path) -> list[Path]:
    """Write ``positions_<case>.png`` and ``distance_<case>.png`` for every case with tips.

    Parameters
    ----------
    tips : PooledTips
        All tips of the run.
    out_dir : Path
        Folder for the PNG files.

    Returns
    -------
    list of Path
        The files written.

    Notes
    -----
    Positions are drawn in pixels of the common image size. When the videos differ in
    size there is no common pixel frame: the heat map is skipped and the histogram is
    drawn in ratios (distance / half diagonal of each tip's video).
    """
    out_dir.mkdir(parents=True, exist_ok=True)
    written = []
    for case_name, count in CASES:
        mask = case_mask(tips, count)
        if not mask.any():
            continue
        slug = CASE_SLUGS[count]
        if tips.width and tips.height:
            written.append(_heatmap(tips.u[mask], tips.v[mask], tips.width, tips.height,
                                    f"{case_name}: tip positions (n={int(mask.sum())})",
                                    out_dir / f"positions_{slug}.png"))
        written.append(_histogram(tips.d_px[mask], tips.ratio[mask], tips.width is not None,
                                  f"{case_name}: distance from image centre to tip",
                                  out_dir / f"distance_{slug}.png"))
    return written


def _heatmap(u: np.ndarray, v: np.ndarray, width: int, height: int, title: str, path: Path) -> Path:
    bins_u = HEATMAP_BINS
    bins_v = max(1, round(HEATMAP_BINS * height / width))
    counts, _, _ = np.histogram2d(u, v, bins=(bins_u, bins_v), range=((0, width), (0, height)))
    fig, ax = plt.subplots(figsize=(6, 6 * height / width + 0.6))
    im = ax.imshow(counts.T, origin="upper", extent=(0, width, height, 0), cmap="hot",
                   interpolation="nearest")
    ax.plot(width / 2, height / 2, "c+", markersize=12, label="image centre")
    ax.set(xlabel="u (px)", ylabel="v (px)", title=title)
    ax.legend(loc="upper right", fontsize=8)
    fig.colorbar(im, ax=ax, label="tips per bin")
    fig.tight_layout()
    _save(fig, path)
    return path


def _histogram(d_px: np.ndarray, ratio: np.ndarray, px_axis: bool, title: str, path: Path) -> Path:
    values, label = (d_px, "distance (px)") if px_axis else (ratio, "distance / half diagonal")
    fig, ax = plt.subplots(figsize=(6, 4))
    ax.hist(values, bins=40, color="tab:blue", edgecolor="white")
    for q, style in ((2, ":"), (50, "--"), (98, ":")):
        x = np.percentile(values, q)
        ax.axvline(x, color="tab:red", linestyle=style, label=f"{q}th percentile {x:.1f}")
    ax.set(xlabel=label, ylabel="tips", title=title)
    ax.legend(fontsize=8)
    fig.tight_layout()
    _save(fig, path)
    return path


def _save(fig, path: Path) -> None:
    """Write ``fig`` as PNG whole or not at all (an interrupted run leaves no half image)."""
    try:
        with atomic_path(path) as tmp:
            fig.savefig(tmp, format="png", dpi=100)
    finally:
        plt.close(fig)
