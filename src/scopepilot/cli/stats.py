"""``scopepilot stats SOURCE --out DIR``: Table I, figures and Appendix G from your own data."""

from __future__ import annotations

from pathlib import Path
from typing import Optional

import typer
from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

from scopepilot.cli.app import app
from scopepilot.cli.errors import fail, warn
from scopepilot.cli.options import choice_parser, int_parser
from scopepilot.cli.params import RATIO_50, pixels_option
from scopepilot.clinical.records import MAX_IMAGE_PX
from scopepilot.vision.model_names import MODEL_HELP, MODEL_METAVAR

KINDS = ("auto", "endovis", "yolo", "track", "video")
ENGINES = ("local", "ray")
MAX_WORKERS = 4096
"""More workers than this is a typo, not a machine."""
EXIT_INTERRUPTED = 130


class RichProgress:
    """Progress bars for videos and frames (a :class:`ProgressSink`).

    The bars appear when the work starts, not on entry: an error found before (a bad
    --out, an unreadable SOURCE) stays the one line it is, without a blank progress line.
    """

    def __init__(self, console: Console) -> None:
        self.bar = Progress(TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(),
                            TimeElapsedColumn(), console=console, transient=False)
        self.started = False

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        if self.started:
            self.bar.stop()
        return False

    def start(self, n_videos: int, n_frames: int | None) -> None:
        self.bar.start()
        self.started = True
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
        "folder of videos (run through the tip detector). A label at NaN/inf is an error "
        "naming the file and line; a tip outside the image leaves its frame out (counted "
        "and reported); a truncated video is counted as far as it decodes and reported. Videos run in parallel; results are cached per video "
        "in DIR/cache, keyed by the files' content, image size, class names and detector, "
        "so a rerun resumes and counts nothing twice. Ctrl-C or SIGTERM stops the workers at "
        "once, keeps the finished videos cached and exits 130. Videos run through the detector trained "
        "on real frames (--model real, CC BY-NC-SA 4.0 data terms; rendered while it is not installed). "
        "DIR must not be SOURCE or "
        "inside it. Bad input is a one-line error (exit code 2); a failed video exits 1. "
        "Example: scopepilot stats ../shared/data/endovis15-pose --out runs/endovis"
    ),
)
def stats(
    source: Path = typer.Argument(..., help="File or folder with labels, track CSVs or videos."),
    out: Path = typer.Option(..., "--out", help="Output folder (created; holds the cache); not inside SOURCE."),
    kind: str = typer.Option("auto", "--kind", metavar="[" + "|".join(KINDS) + "]",
                             parser=choice_parser("--kind", KINDS),
                             help="SOURCE kind; auto guesses from file names."),
    width: Optional[int] = pixels_option(
        "--width", f"Image width, px (1 to {MAX_IMAGE_PX}): required for track CSVs, overrides "
                   "YOLO/EndoVis; ignored for videos.", default=None),
    height: Optional[int] = pixels_option("--height", "Image height, px (with --width).", default=None),
    engine: str = typer.Option("local", "--engine", metavar="[local|ray]",
                               parser=choice_parser("--engine", ENGINES),
                               help="local: process pool on this machine; ray: Ray tasks."),
    address: Optional[str] = typer.Option(
        None, "--address", help="Ray only: an existing cluster (e.g. 'auto' or ray://host:10001); "
                                "default starts a local Ray instance."),
    workers: Optional[int] = typer.Option(
        None, "--workers", metavar="N", parser=int_parser("--workers", 1, MAX_WORKERS, "workers"),
        help="Parallel workers (default: all CPU cores)."),
    model: Optional[str] = typer.Option(None, "--model", metavar=MODEL_METAVAR,
                                        help="Video only: " + MODEL_HELP + " Default: real (rendered, with a "
                                             "warning, while the real-trained file is not installed)."),
    ratio_50: str = typer.Option("percentile", "--ratio-50", metavar="[percentile|mean]",
                                 parser=choice_parser("--ratio-50", RATIO_50),
                                 help="ratio_0.5 of Appendix G: 'percentile' or 'mean'."),
    no_cache: bool = typer.Option(False, "--no-cache", help="Recompute every video; write no cache."),
    no_figures: bool = typer.Option(False, "--no-figures", help="Skip the PNG figures."),
) -> None:
    from pydantic import ValidationError

    from scopepilot.cli.errors import validation_message
    from scopepilot.clinical.engine import EngineConfig
    from scopepilot.clinical.sources import DefaultDetectorFactory

    try:
        config = EngineConfig(engine=engine, workers=workers, address=address)
    except ValidationError as e:
        fail(validation_message(e, rename={"workers": "--workers", "address": "--address"}))
    model_path = _model_path(model)
    # One worker in this process may use both cores for inference; a pool runs one thread per worker.
    threads = 2 if workers == 1 else 1
    # no --model: the factory picks the default itself, and warns only if a video needs it
    factory = DefaultDetectorFactory(str(model_path) if model_path else None, threads=threads)
    report, table = _run(source, out, kind, width, height, config, factory, ratio_50,
                         figures=not no_figures, use_cache=not no_cache)
    _print_summary(report)
    if table is None:
        _exit_failed(report, out)
    typer.echo(f"wrote {out / 'table.csv'}, {out / 'table.md'} and {len(report.files) - 2} more")
    if report.advice is not None:
        a = report.advice
        typer.echo(f"Appendix G for {a.width}x{a.height}: {a.r_min_px:.1f} <= r <= {a.r_max_px:.1f} px, "
                   f"r < R <= {a.R_max_px:.1f} px")
    elif report.no_advice:
        warn(f"no Appendix G advice: {report.no_advice}")


def _model_path(model: str | None) -> Path | None:
    """The file ``--model`` names (a model name or a path), ``None`` when omitted; a missing file is one line."""
    from scopepilot.cli.track import resolve_model_option

    if model is None:
        return None
    path = resolve_model_option(model)
    if not path.is_file():
        fail(f"--model: {model} is not a file; pass an ONNX detector export or a model name "
             f"({MODEL_METAVAR}), or leave --model out for the default detector")
    return path


def _run(source, out, kind, width, height, config, factory, ratio_50, figures, use_cache):
    """run_stats under a progress bar, with every expected failure as a one-line error.

    SIGTERM is turned into the interrupt Ctrl-C raises, so ``kill`` also stops the
    workers at once instead of leaving them running for minutes.
    """
    from scopepilot.clinical.engine import RunInterrupted
    from scopepilot.clinical.pipeline import run_stats
    from scopepilot.clinical.sources import SourceError
    from scopepilot.clinical.table1 import TableError
    from scopepilot.outputs import OutputError, sigterm_as_interrupt

    console = Console(stderr=True)
    try:
        with sigterm_as_interrupt(), RichProgress(console) as progress:
            return run_stats(source, out, kind, width, height, config, factory, progress,
                             ratio_50=ratio_50, figures=figures, use_cache=use_cache)
    except RunInterrupted as stop:
        r = stop.result
        done = len(r.from_cache) + len(r.computed)
        fail(f"interrupted: {done} of {done + len(r.failed) + len(r.pending)} video(s) finished and "
             f"are cached in {out / 'cache'}, {len(r.pending)} not finished; rerun the same command "
             f"to resume (status in {out / 'report.json'})", code=EXIT_INTERRUPTED)
    except KeyboardInterrupt:
        fail("interrupted; finished videos are cached, rerun the same command to resume",
             code=EXIT_INTERRUPTED)
    except (SourceError, OutputError, TableError, RuntimeError) as e:
        fail(str(e))
    except OSError as e:
        fail(_os_error_message(e, out))


def _os_error_message(err: OSError, out: Path) -> str:
    """An OSError as ``option: file: cause; fix``: writing into --out, or reading SOURCE."""
    name = err.filename or ""
    reason = err.strerror or str(err)
    try:
        writing = not name or Path(out).resolve() in Path(name).resolve().parents or \
            Path(name).resolve() == Path(out).resolve()
    except (OSError, ValueError):
        writing = True
    if writing:
        return f"--out: cannot write {name or out} ({reason}); choose a writable folder with free space"
    return f"SOURCE: cannot read {name} ({reason}); check the path and its permissions"


def _print_summary(report) -> None:
    """Counts, every note (zeros too), and the warnings the table carries."""
    from scopepilot.clinical.pipeline import warning_lines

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
    for line in warning_lines(report):
        typer.echo(f"warning: {line}")


def _exit_failed(report, out: Path) -> None:
    """The failed videos, then exit: 2 when every failure is the input's fault, else 1.

    A malformed or corrupt file (NaN positions, a binary file, every tip outside the
    image) is one ``error:`` line per file naming it and the fix; a crash while
    processing (rerunning may help) is listed with the hint to resume.
    """
    if all(name in report.bad_input for name in report.failed):
        *others, last = report.failed.values()
        for err in others:  # plain echo, not Rich markup: "[x].json" is printed as it is
            typer.echo(f"error: {err}", err=True)
        fail(last)
    # plain echo, not Rich: a video named "[x].avi" is printed as it is
    for name, err in report.failed.items():
        typer.echo(f"FAILED {name}: {err}", err=True)
    typer.echo(f"no table written; finished videos are cached in {out / 'cache'}: "
               "fix the cause and rerun the same command to resume", err=True)
    raise typer.Exit(1)
