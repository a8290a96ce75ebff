"""Figures of a closed-loop run (PNG, matplotlib's non-interactive backend)."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from scopepilot.outputs import atomic_path  # noqa: E402


def _save(fig, path: Path) -> Path:
    """Save ``fig`` as ``path`` whole or not at all (temporary file + rename), and free it."""
    path = Path(path)
    try:
        fig.tight_layout()
        # the temporary name ends in .part: the format must be given, not guessed from it
        with atomic_path(path) as tmp:
            fig.savefig(tmp, dpi=110, format=path.suffix.lstrip(".") or "png")
    finally:
        plt.close(fig)
    return path


def pixel_distance(ts, tip_names, r_px, R_px, title, path: Path) -> Path:
    """Pixel distance of each tip and of the tracking point against time, with r and R."""
    fig, ax = plt.subplots(figsize=(8, 4))
    for i, name in enumerate(tip_names):
        ax.plot(ts["t"], ts["tip_d"][:, i], lw=1, label=f"tip {name}")
    ax.plot(ts["t"], ts["track_d"], "k", lw=1.6, label="tracking point")
    ax.axhline(r_px, color="tab:green", ls="--", label=f"r = {r_px:.0f} px")
    ax.axhline(R_px, color="tab:red", ls="--", label=f"R = {R_px:.0f} px")
    ax.set_xlabel("time (s)")
    ax.set_ylabel("distance to image centre (px)")
    ax.set_title(title)
    ax.legend(loc="upper right", fontsize=8)
    ax.grid(alpha=0.3)
    return _save(fig, path)


def image_paths(ts, tip_names, camera, r_px, R_px, title, path: Path) -> Path:
    """Tip paths in the image plane with the r and R circles and the image border."""
    fig, ax = plt.subplots(figsize=(7, 5.6))
    ax.add_patch(plt.Rectangle((0, 0), camera.width, camera.height, fill=False, color="k", lw=1.5))
    th = np.linspace(0, 2 * np.pi, 200)
    for rad, c, lab in ((r_px, "tab:green", "r"), (R_px, "tab:red", "R")):
        ax.plot(camera.u0 + rad * np.cos(th), camera.v0 + rad * np.sin(th), ls="--", color=c, label=lab)
    for i, name in enumerate(tip_names):
        uv = ts["tip_uv"][:, i]
        ax.plot(uv[:, 0], uv[:, 1], lw=0.9, label=f"tip {name}")
        ok = np.flatnonzero(np.isfinite(uv[:, 0]))
        if ok.size:
            ax.plot(*uv[ok[0]], "o", ms=5, color="k")
    ax.plot(ts["track_uv"][:, 0], ts["track_uv"][:, 1], "k", lw=1.2, alpha=0.6, label="tracking point")
    ax.plot(camera.u0, camera.v0, "+", color="k", ms=12)
    lo_u = min(0.0, np.nanmin(ts["tip_uv"][..., 0], initial=0.0)) - 20
    hi_u = max(camera.width, np.nanmax(ts["tip_uv"][..., 0], initial=0.0)) + 20
    lo_v = min(0.0, np.nanmin(ts["tip_uv"][..., 1], initial=0.0)) - 20
    hi_v = max(camera.height, np.nanmax(ts["tip_uv"][..., 1], initial=0.0)) + 20
    ax.set_xlim(lo_u, hi_u)
    ax.set_ylim(hi_v, lo_v)  # image v grows downwards
    ax.set_aspect("equal")
    ax.set_xlabel("u (px)")
    ax.set_ylabel("v (px)")
    ax.set_title(title + " (dot: start)")
    ax.legend(loc="upper right", fontsize=8)
    return _save(fig, path)


def lens_path_3d(ts, tip_names, p_rcm, title, path: Path) -> Path:
    """Lens path in 3-D with the RCM and the instruments' paths (mm, base frame)."""
    fig = plt.figure(figsize=(7, 6))
    ax = fig.add_subplot(projection="3d")
    p = ts["p_cam"] * 1e3
    ax.plot(p[:, 0], p[:, 1], p[:, 2], "k", lw=1.8, label="lens")
    if len(p):
        ax.plot([p_rcm[0] * 1e3, p[0, 0]], [p_rcm[1] * 1e3, p[0, 1]], [p_rcm[2] * 1e3, p[0, 2]], color="grey",
                lw=3, alpha=0.5, label="shaft at t = 0")
    ax.scatter(*(np.asarray(p_rcm) * 1e3), color="tab:red", s=40, label="RCM")
    for i, name in enumerate(tip_names):
        w = ts["tip_world"][:, i] * 1e3
        ax.plot(w[:, 0], w[:, 1], w[:, 2], lw=0.9, label=f"tip {name}")
    ax.set_xlabel("x (mm)")
    ax.set_ylabel("y (mm)")
    ax.set_zlabel("z (mm)")
    ax.set_title(title)
    ax.legend(fontsize=8)
    return _save(fig, path)


def joints(ts, robot, title, path: Path) -> Path:
    """Joint angles and joint speeds against time, with their limits."""
    fig, (a1, a2) = plt.subplots(2, 1, figsize=(8, 6.5), sharex=True)
    colours = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    t = ts["t"]
    for j in range(6):
        c = colours[j % len(colours)]
        a1.plot(t, np.degrees(ts["q"][:, j]), color=c, lw=1, label=f"q{j + 1}")
        a2.plot(t, np.degrees(ts["qd"][:, j]), color=c, lw=1, label=f"q̇{j + 1}")
    q_span = np.degrees(np.nanmax(np.abs(ts["q"]), initial=0.0)) if len(t) else 180
    for j in range(6):
        c = colours[j % len(colours)]
        for lim in np.degrees(robot.qlim[:, j]):
            if abs(lim) <= 1.3 * q_span + 30:
                a1.axhline(lim, color=c, ls=":", lw=0.8)
        a2.axhline(np.degrees(robot.qd_max[j]), color=c, ls=":", lw=0.8)
        a2.axhline(-np.degrees(robot.qd_max[j]), color=c, ls=":", lw=0.8)
    a1.set_ylabel("joint angle (°)  dotted: limits in view")
    a2.set_ylabel("joint speed (°/s)  dotted: limits")
    a2.set_xlabel("time (s)")
    a1.set_title(title)
    a1.legend(ncol=6, fontsize=8, loc="upper right")
    a1.grid(alpha=0.3)
    a2.grid(alpha=0.3)
    return _save(fig, path)
