"""Every controller on every scenario: one table and one figure (``scopepilot compare``)."""

from __future__ import annotations

import csv
import math
from pathlib import Path
from typing import Callable

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from scopepilot.sim.loop import ClosedLoopSimulator  # noqa: E402
from scopepilot.sim.scenario import Scenario  # noqa: E402

COLUMNS = ("scenario", "controller", "robot", "duration_s", "steps", "pixel_error_mean_px", "pixel_error_p98_px",
           "inside_R_fraction", "in_view_fraction", "image_shake", "camera_path_m", "roll_error_max_rad",
           "insertion_violations", "definition_band_fraction", "rcm_error_max_m", "joint_limit_violations",
           "unreachable_steps", "wall_time_s", "realtime_factor", "status")


def run_comparison(scenarios: list[Scenario], controllers: list[str], robots: list[str],
                   on_run: Callable[[str, int, int], None] | None = None,
                   on_step: Callable[[int, int], None] | None = None) -> list[dict]:
    """One row of metrics per scenario × controller × robot, in that order."""
    rows = []
    total = len(scenarios) * len(controllers) * len(robots)
    for sc in scenarios:
        for robot in robots:
            for ctrl in controllers:
                if on_run is not None:
                    on_run(f"{sc.name} / {ctrl} / {robot}", len(rows), total)
                res = ClosedLoopSimulator(sc, robot=robot, controller=ctrl).run(progress=on_step)
                rows.append({k: res.metrics.get(k) for k in COLUMNS})
    return rows


def _fmt(v) -> str:
    if isinstance(v, float):
        if not math.isfinite(v):
            return "nan"
        return f"{v:.3g}" if abs(v) < 1e4 else f"{v:.3e}"
    return str(v)


def write_comparison(rows: list[dict], out: Path) -> dict[str, Path]:
    """``compare.csv``, ``compare.md`` and ``compare.png`` in ``out``."""
    out.mkdir(parents=True, exist_ok=True)
    paths = {"csv": out / "compare.csv", "md": out / "compare.md", "png": out / "compare.png"}
    with open(paths["csv"], "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=COLUMNS)
        w.writeheader()
        w.writerows(rows)
    shown = ("scenario", "controller", "robot", "pixel_error_mean_px", "pixel_error_p98_px", "inside_R_fraction",
             "in_view_fraction", "image_shake", "camera_path_m", "roll_error_max_rad", "insertion_violations",
             "definition_band_fraction", "rcm_error_max_m", "unreachable_steps")
    lines = ["| " + " | ".join(shown) + " |", "|" + "---|" * len(shown)]
    lines += ["| " + " | ".join(_fmt(r[k]) for k in shown) + " |" for r in rows]
    paths["md"].write_text(
        "# scopepilot compare\n\nPixel error: tracking point to image centre. `image_shake`: time-mean angular "
        "speed of the camera (rad/s). All columns of every run are in compare.csv.\n\n" + "\n".join(lines) + "\n")
    _figure(rows, paths["png"])
    return paths


def _figure(rows: list[dict], path: Path) -> None:
    scenarios = list(dict.fromkeys(r["scenario"] for r in rows))
    labels = list(dict.fromkeys(f"{r['controller']} ({r['robot']})" for r in rows))
    fig, axes = plt.subplots(1, 3, figsize=(15, 4.5))
    width = 0.8 / max(1, len(labels))
    x = np.arange(len(scenarios))
    for j, lab in enumerate(labels):
        sel = {r["scenario"]: r for r in rows if f"{r['controller']} ({r['robot']})" == lab}
        err = [sel[s]["pixel_error_mean_px"] if s in sel else np.nan for s in scenarios]
        shake = [sel[s]["image_shake"] if s in sel else np.nan for s in scenarios]
        axes[0].bar(x + j * width, err, width, label=lab)
        axes[1].bar(x + j * width, shake, width, label=lab)
        axes[2].scatter(shake, err, label=lab, s=30)
    for ax, title in ((axes[0], "centring error: mean pixel error (px)"), (axes[1], "image shake (rad/s)")):
        ax.set_xticks(x + 0.4 - width / 2)
        ax.set_xticklabels(scenarios)
        ax.set_title(title)
        ax.grid(axis="y", alpha=0.3)
    axes[2].set_xlabel("image shake (rad/s)")
    axes[2].set_ylabel("mean pixel error (px)")
    axes[2].set_title("trade-off (lower left is better)")
    axes[2].grid(alpha=0.3)
    axes[0].legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
