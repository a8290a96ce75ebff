"""``scopepilot stats SOURCE --out DIR``: Table I, figures and Appendix G from your own data."""

from __future__ import annotations

from enum import Enum
from pathlib import Path
from typing import Optional

import typer
from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

from scopepilot.cli.app import app


class Kind(str, Enum):
    auto = "auto"
    endovis = "endovis"
    yolo = "yolo"
    track = "track"
    video = "video"


class Engine(str, Enum):
    local = "local"
    ray = "ray"


class RichProgress:
    """Progress bars for videos and frames (a :class:`ProgressSink`)."""

    def __init__(self, console: Console) -> None:
        self.bar = Progress(TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(),
                            TimeElapsedColumn(), console=console, transient=False)

    def __enter__(self):
        self.bar.__enter__()
        return self

    def __exit__(self, *exc):
        return self.bar.__exit__(*exc)

    def start(self, n_videos: int, n_frames: int | None) -> None:
        self.videos = self.bar.add_task("videos", total=n_videos)
        self.frame_task = self.bar.add_task("frames", total=n_frames)

    def frames(self, n: int) -> None:
        self.bar.advance(self.frame_task, n)

    def video_done(self, name: str, n_frames: int, cached: bool) -> None:
        self.bar.advance(self.videos, 1)


@app.command(
    "stats",
    help=(
        "Statistics of instrument-tip positions like seed 001's Table I, from your own "
        "recordings or labels. For the distance from the image centre to every tip: the "
        "2nd/25th/50th/75th/98th percentile (numpy linear) and the mean, in px and as a ratio "
        "of the half diagonal; per instrument class and in total; for all frames and for "
        "frames with exactly 1, 2, 3, 4 instruments. Writes DIR/table.csv, table.md, "
        "positions_*.png (heat map), distance_*.png (histogram), params.txt (Appendix G r "
        "and R for the source's resolution) and report.json. SOURCE: EndoVis'15 pose JSON "
        "(file or folder), a YOLO label folder, a `scopepilot track` CSV, or a video / "
        "folder of videos (run through the tip detector). Videos run in parallel; results "
        "are cached per video in DIR/cache, so a rerun resumes and counts nothing twice. "
        "Example: scopepilot stats ../shared/data/endovis15-pose --out runs/endovis"
    ),
)
def stats(
    source: Path = typer.Argument(..., help="File or folder with labels, track CSVs or videos."),
    out: Path = typer.Option(..., "--out", help="Output folder (created; holds the cache)."),
    kind: Kind = typer.Option(Kind.auto, "--kind", help="SOURCE kind; auto guesses from file names."),
    width: Optional[int] = typer.Option(
        None, "--width", help="Image width, px: required for track CSVs, overrides YOLO/EndoVis."),
    height: Optional[int] = typer.Option(None, "--height", help="Image height, px (with --width)."),
    engine: Engine = typer.Option(Engine.local, "--engine",
                                  help="local: process pool on this machine; ray: Ray tasks."),
    address: Optional[str] = typer.Option(
        None, "--address", help="Ray only: an existing cluster (e.g. 'auto' or ray://host:10001); "
                                "default starts a local Ray instance."),
    workers: Optional[int] = typer.Option(
        None, "--workers", min=1, help="Parallel workers (default: all CPU cores)."),
    model: Optional[Path] = typer.Option(None, "--model",
                                         help="Video only: detector model file for the default detector."),
    ratio_50: str = typer.Option("percentile", "--ratio-50",
                                 help="ratio_0.5 of Appendix G: 'percentile' or 'mean'."),
    no_cache: bool = typer.Option(False, "--no-cache", help="Recompute every video; write no cache."),
    no_figures: bool = typer.Option(False, "--no-figures", help="Skip the PNG figures."),
) -> None:
    from pydantic import ValidationError

    from scopepilot.clinical.engine import EngineConfig
    from scopepilot.clinical.pipeline import run_stats
    from scopepilot.clinical.sources import DefaultDetectorFactory, SourceError

    console = Console(stderr=True)
    if ratio_50 not in ("percentile", "mean"):
        typer.echo(f"Error: --ratio-50 must be 'percentile' or 'mean', got {ratio_50!r}", err=True)
        raise typer.Exit(2)
    try:
        config = EngineConfig(engine=engine.value, workers=workers, address=address)
    except ValidationError as e:
        typer.echo(f"Error: {e.errors()[0]['msg'].removeprefix('Value error, ')}", err=True)
        raise typer.Exit(2) from None
    # One worker in this process may use both cores for inference; a pool runs one thread per worker.
    threads = 2 if workers == 1 else 1
    factory = DefaultDetectorFactory(str(model) if model else None, threads=threads)
    try:
        with RichProgress(console) as progress:
            report, table = run_stats(source, out, kind.value, width, height, config, factory,
                                      progress, ratio_50=ratio_50, figures=not no_figures,
                                      use_cache=not no_cache)
    except (SourceError, RuntimeError) as e:
        typer.echo(f"Error: {e}", err=True)
        raise typer.Exit(2) from None
    typer.echo(f"{report.videos} video(s) ({report.videos_from_cache} from cache), "
               f"{report.frames} frames, {report.tips} tips")
    # every counter is shown, zeros too: a reader should see that e.g. no HeadPoint lacked an id
    issues = {k: v for k, v in report.notes.items() if k != "unlabelled_frames"}
    if report.notes.get("unlabelled_frames"):
        typer.echo(f"skipped {report.notes['unlabelled_frames']} unlabelled frames (not counted)")
    for k, v in issues.items():
        typer.echo(f"note: {k.replace('_', ' ')}: {v}")
    if report.frames_over_4:
        typer.echo(f"note: {report.frames_over_4} frames with more than 4 tips (cumulative case only)")
    if table is None:
        for name, err in report.failed.items():
            typer.echo(f"FAILED {name}: {err}", err=True)
        typer.echo(f"no table written; finished videos are cached in {out / 'cache'}: "
                   "fix the cause and rerun the same command to resume", err=True)
        raise typer.Exit(1)
    typer.echo(f"wrote {out / 'table.csv'}, {out / 'table.md'} and {len(report.files) - 2} more")
    if report.advice is not None:
        a = report.advice
        typer.echo(f"Appendix G for {a.width}x{a.height}: {a.r_min_px:.1f} <= r <= {a.r_max_px:.1f} px, "
                   f"r < R <= {a.R_max_px:.1f} px")
