"""``scopepilot track``: tip localization on a video, image folder or camera, open-loop command."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Optional

import typer
import yaml
from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn, TimeRemainingColumn

from scopepilot.cli.app import app

console = Console(stderr=True)


@app.command(
    "track",
    help=(
        "Run seed 000's tip localization (YOLO tip regions → Algorithm B barycenters → Eq. 14 "
        "tracking point) on INPUT and compute, in open loop, the lens velocity the space-vector "
        "law would command. Tips are carried between frames as in `simulate --vision`: a tip the "
        "detector misses is held up to --hold seconds, moving with the tips still found, and a tip "
        "found twice (one box per open blade) counts once; --hold 0 with tracks.merge_px 0 in "
        "--config treats each frame alone, as the seed. INPUT is a video file, a folder of images, or a camera index (0, 1, …). "
        "Writes an annotated video (ROIs, tip barycenters, tracking point, r and R circles, commanded "
        "direction and speed) and a long-format CSV: one row per tip per frame, an empty frame as "
        "one row with n_tips=0. Rows are flushed as they are computed, so an abort keeps them."
    ),
)
def track(
    input: str = typer.Argument(..., help="Video file, folder of images, or camera index."),
    model: Optional[Path] = typer.Option(None, "--model", "-m", help="ONNX detector (Ultralytics export); default: the shipped model."),
    out: Optional[Path] = typer.Option(None, "--out", "-o", help="Annotated video (.mp4). Omit to skip drawing."),
    csv: Path = typer.Option(Path("tips.csv"), "--csv", help="Per-frame CSV output."),
    config: Optional[Path] = typer.Option(None, "--config", help="YAML with 'perception' (algorithm_b, fusion), 'space_vector' (profile, weighting) and 'tracks' (hold_s, gate_px, confirm_frames, merge_px) sections."),
    hold: Optional[float] = typer.Option(None, "--hold", help="Seconds a tip the detector misses is held (0: only each frame's tips); default: tracks.hold_s of --config, else 0.3."),
    conf: float = typer.Option(0.25, "--conf", min=0.0, max=1.0, help="Detector confidence threshold."),
    otsu: bool = typer.Option(False, "--otsu", help="Algorithm B with an automatic (Otsu) threshold instead of [tr_min, tr_max]."),
    hfov_deg: float = typer.Option(70.0, "--hfov", help="Horizontal field of view of the camera (degrees)."),
    r_px: Optional[float] = typer.Option(None, "--r", help="Inner radius r (px): no motion inside."),
    R_px: Optional[float] = typer.Option(None, "--R", help="Outer radius R (px): full speed V_max outside."),
    v_max: Optional[float] = typer.Option(None, "--vmax", help="V_max (m/s)."),
    mode: str = typer.Option("fused", "--mode", help="'fused': V_s(d)·n of the Eq. 14 point (seed 000); 'tips': Σ γ_i V_s(d_i) n_i (seed 001 E.1)."),
    fps: float = typer.Option(30.0, "--fps", help="Frame rate for time_s when INPUT is a folder (videos use their own)."),
    max_frames: Optional[int] = typer.Option(None, "--max-frames", min=1, help="Stop after this many frames."),
    threads: int = typer.Option(2, "--threads", min=1, help="ONNX Runtime intra-op threads."),
    class_nms: bool = typer.Option(False, "--class-nms", help="Class-wise NMS (Ultralytics' default) instead of one box per tip."),
    spin: bool = typer.Option(False, "--spin", help="Busy-waiting ONNX Runtime threads: faster on an idle CPU, slower on a shared one."),
) -> None:
    from scopepilot.control.space_vector import SpaceVectorParams
    from scopepilot.vision import ModelLoadError, PerceptionConfig, TipPipeline, load_detector
    from scopepilot.vision.sources import SourceError, open_source
    from scopepilot.vision.tip_tracks import TipTrackConfig, TipTracks
    from scopepilot.vision.tracker import run_track

    if mode not in ("fused", "tips"):
        raise typer.BadParameter(f"--mode must be 'fused' or 'tips', got '{mode}'")
    cfg_data: dict = {}
    if config is not None:
        if not config.is_file():
            raise typer.BadParameter(f"config file '{config}' not found", param_hint="--config")
        cfg_data = yaml.safe_load(config.read_text()) or {}
    try:
        perception = PerceptionConfig.model_validate(cfg_data.get("perception", {}))
        if otsu:
            perception = perception.model_copy(update={"algorithm_b": perception.algorithm_b.model_copy(update={"threshold": "otsu"})})
        sv = SpaceVectorParams.model_validate(cfg_data.get("space_vector", {}))
        overrides = {k: v for k, v in (("r_px", r_px), ("R_px", R_px), ("v_max", v_max)) if v is not None}
        if overrides:
            profile = type(sv.profile).model_validate({**sv.profile.model_dump(), **overrides})
            sv = sv.model_copy(update={"profile": profile})
        tracks = TipTracks(TipTrackConfig.from_mapping(cfg_data.get("tracks"),
                                                       **({"hold_s": hold} if hold is not None else {})))
    except ValueError as exc:
        console.print(f"[red]error:[/red] invalid parameters: {exc}")
        raise typer.Exit(2) from exc
    try:
        detector = load_detector(model, conf=conf, threads=threads, spin=spin, agnostic=not class_nms)
        source = open_source(input, fps=fps, max_frames=max_frames)
    except (ModelLoadError, SourceError) as exc:
        console.print(f"[red]error:[/red] {exc}")
        raise typer.Exit(2) from exc

    pipeline = TipPipeline(detector, perception)
    columns = [TextColumn("[bold]track"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn(), TimeRemainingColumn()]
    with Progress(*columns, console=console, transient=False) as progress:
        task = progress.add_task("frames", total=source.n_frames)
        try:
            summary = run_track(source, pipeline, csv, out, sv, math.radians(hfov_deg), mode,  # type: ignore[arg-type]
                                on_frame=lambda i: progress.advance(task), tracks=tracks)
        except KeyboardInterrupt:
            console.print(f"[yellow]interrupted[/yellow]: rows so far are in {csv}")
            raise typer.Exit(130)
        except (RuntimeError, OSError) as exc:  # e.g. the annotated video cannot be written
            console.print(f"[red]error:[/red] {exc}; rows so far are in {csv}")
            raise typer.Exit(1) from exc
    console.print(
        f"{summary.frames} frames ({summary.frames_with_tips} with tips, {summary.frames_with_held} with a tip held, "
        f"{summary.bad_frames} unreadable) "
        f"in {summary.wall_s:.1f} s = {summary.fps:.1f} frames/s → {csv}" + (f", {out}" if out else "")
    )
