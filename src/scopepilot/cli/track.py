"""``scopepilot track``: tip localization on a video, image folder or camera, open-loop command."""

from __future__ import annotations

import math
import os
from pathlib import Path
from typing import Optional

import typer
from pydantic import ValidationError
from rich.console import Console
from rich.markup import escape
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn, TimeRemainingColumn

from scopepilot.cli.app import app
from scopepilot.cli.errors import fail, finite_option, validation_message, warn
from scopepilot.vision.model_names import MODEL_HELP, MODEL_METAVAR
from scopepilot.yaml_files import YamlFileError, load_yaml

console = Console(stderr=True)

#: the sections a --config file may hold
CONFIG_SECTIONS = ("perception", "space_vector", "tracks", "scope")
#: containers cv2.VideoWriter writes with the mp4v codec (any other name fails only at the first frame)
VIDEO_SUFFIXES = (".mp4", ".m4v", ".mov", ".avi", ".mkv")
#: the command-line options that override fields of the speed profile
PROFILE_OPTIONS = {"r_px": "--r", "R_px": "--R", "v_max": "--vmax"}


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
        "one row with n_tips=0. Rows are flushed as they are computed, so an abort keeps them; "
        "Ctrl-C and SIGTERM (kill) stop the same way, with the video finalized (playable) up to "
        "the last frame written. An output that is an input (the video, an image of the folder, "
        "--model, --config) is refused before any work. The default detector is the one trained on real "
        "laparoscopic frames (--model real; CC BY-NC-SA 4.0 data terms, a notice says so); --model rendered "
        "is the render-trained one, free of them. Until the real-trained file is installed the default "
        "falls back to the rendered model with a warning."
    ),
)
def track(
    input: str = typer.Argument(..., help="Video file, folder of images, or camera index."),
    model: Optional[str] = typer.Option(None, "--model", "-m", metavar=MODEL_METAVAR,
                                        help=MODEL_HELP + " Default: real (rendered while the real-trained file is not installed)."),
    out: Optional[Path] = typer.Option(None, "--out", "-o", help="Annotated video (.mp4; .m4v, .mov, .avi, .mkv also work). Omit to skip drawing."),
    csv: Path = typer.Option(Path("tips.csv"), "--csv", help="Per-frame CSV output."),
    config: Optional[Path] = typer.Option(None, "--config", help="YAML with 'perception' (algorithm_b, fusion), 'space_vector' (profile, weighting), 'tracks' (hold_s, gate_px, confirm_frames, merge_px) and 'scope' (insertion, tissue_distance in m, roll_deg: the fixed scope state of the open loop) sections."),
    hold: Optional[float] = typer.Option(None, "--hold", help="Seconds a tip the detector misses is held (0: only each frame's tips); default: tracks.hold_s of --config, else 0.3."),
    conf: float = typer.Option(0.25, "--conf", min=0.0, max=1.0, help="Detector confidence threshold."),
    otsu: bool = typer.Option(False, "--otsu", help="Algorithm B with an automatic (Otsu) threshold instead of the fixed band tr_min..tr_max."),
    hfov_deg: Optional[float] = typer.Option(None, "--hfov", show_default="70", help="Horizontal field of view of the camera (degrees, between 0 and 180): square pixels, the principal point at the image centre, no distortion. Or --camera."),
    camera_file: Optional[Path] = typer.Option(None, "--camera", help="A camera file (the `scopepilot run` format, e.g. from `scopepilot calibrate camera`: width, height, fu, fv, u0, v0, distortion): its intrinsics replace --hfov and each tip is undistorted before the fusion, so the CSV's tips, the tracking point and the command are in the ideal (pinhole) image. Frames of another size are refused as bad frames."),
    r_px: Optional[float] = typer.Option(None, "--r", help="Inner radius r (px): no motion inside."),
    R_px: Optional[float] = typer.Option(None, "--R", help="Outer radius R (px): full speed V_max outside."),
    v_max: Optional[float] = typer.Option(None, "--vmax", help="V_max (m/s)."),
    mode: str = typer.Option("fused", "--mode", help="'fused': V_s(d)·n of the Eq. 14 point (seed 000); 'tips': Σ γ_i V_s(d_i) n_i (seed 001 E.1)."),
    fps: float = typer.Option(30.0, "--fps", help="Frame rate (frames/s, > 0) for time_s when INPUT is a folder, or a video or camera that reports none (videos use their own)."),
    max_frames: Optional[int] = typer.Option(None, "--max-frames", min=1, help="Stop after this many frames."),
    threads: Optional[int] = typer.Option(None, "--threads", min=1, show_default="2, or the cores available if fewer",
                                          help="ONNX Runtime intra-op threads; more than the CPU cores available is lowered to that number, with a warning."),
    iou: Optional[float] = typer.Option(None, "--iou", min=0.01, max=1.0, help="NMS IoU threshold; default: the one the model file carries (0.5 for the real-trained model), else 0.7."),
    score: Optional[str] = typer.Option(None, "--score", metavar="max|any", help="A box's confidence: 'max', its best class's score, or 'any', 1 - prod(1 - p_c), the chance that it holds some instrument; default: the one the model file carries ('any' for the real-trained model), else 'max'."),
    class_nms: bool = typer.Option(False, "--class-nms", help="Class-wise NMS (Ultralytics' default) instead of one box per tip."),
    spin: bool = typer.Option(False, "--spin", help="Busy-waiting ONNX Runtime threads: faster on an idle CPU, slower on a shared one."),
) -> None:
    from scopepilot.outputs import sigterm_as_interrupt
    from scopepilot.vision import ModelLoadError, TipPipeline, load_detector
    from scopepilot.vision.sources import SourceError, open_source
    from scopepilot.vision.tracker import run_track

    if mode not in ("fused", "tips"):
        fail(f"--mode: must be 'fused' or 'tips', got '{mode}'")
    check_score_option(score)
    if camera_file is not None and hfov_deg is not None:
        fail("--hfov: give --hfov or --camera, not both (the camera file holds the intrinsics)")
    hfov_deg = 70.0 if hfov_deg is None else hfov_deg
    _check_numbers(fps=fps, hfov_deg=hfov_deg)
    camera = _camera(camera_file) if camera_file is not None else None
    threads = _bounded_threads(threads)
    cfg_data = _load_config(config) if config is not None else {}
    perception, sv, tracks = _parameters(cfg_data, config, otsu, {"r_px": r_px, "R_px": R_px, "v_max": v_max}, hold)
    scope = _scope(cfg_data, config)
    model_path = resolve_model_option(model)
    _check_outputs(input, model_path, config, csv, out, camera_file)
    try:
        detector = load_detector(model_path, conf=conf, iou=iou, threads=threads, spin=spin, agnostic=not class_nms,
                                 score=score)
        source = open_source(input, fps=fps, max_frames=max_frames)
    except (ModelLoadError, SourceError) as exc:
        fail(str(exc))

    pipeline = TipPipeline(detector, perception, camera=camera)  # a distorted camera file: tips undistorted
    columns = [TextColumn("[bold]track"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn(), TimeRemainingColumn()]
    kept = escape(str(csv)) + (f", the annotated frames so far in {escape(str(out))}" if out else "")
    # kill (SIGTERM) takes the Ctrl-C path: run_track's `finally` releases the video writer, so the
    # MP4 gets its index and stays playable, and the CSV keeps every row written
    with sigterm_as_interrupt(), Progress(*columns, console=console, transient=False) as progress:
        task = progress.add_task("frames", total=source.n_frames)
        try:
            summary = run_track(source, pipeline, csv, out, sv, math.radians(hfov_deg), mode,  # type: ignore[arg-type]
                                on_frame=lambda i: progress.advance(task), tracks=tracks, scope=scope,
                                camera=camera)
        except KeyboardInterrupt:
            console.print(f"[yellow]interrupted[/yellow]: rows so far are in {kept}")
            raise typer.Exit(130)
        except (RuntimeError, OSError) as exc:  # e.g. the disk fills while the video is written
            console.print(f"[red]error:[/red] {escape(str(exc))}; rows so far are in {kept}")
            raise typer.Exit(1) from exc
    console.print(escape(
        f"{summary.frames} frames ({summary.frames_with_tips} with tips, {summary.frames_with_held} with a tip held, "
        f"{summary.bad_frames} unreadable) "
        f"in {summary.wall_s:.1f} s = {summary.fps:.1f} frames/s → {csv}" + (f", {out}" if out else "")
    ), soft_wrap=True)


def resolve_model_option(spec: str | None, default: str = "real", option: str = "--model") -> Path:
    """The detector file of ``--model`` (a name or a path), ``default`` when it is omitted.

    A missing default real-trained model falls back to the rendered one with a one-line
    warning; a named model that is not installed is a one-line error.
    """
    from scopepilot.vision.model_names import ModelNameError, resolve_model

    try:
        choice = resolve_model(spec, default)
    except ModelNameError as exc:
        fail(f"{option}: {exc}")
    if choice.fallback is not None:
        warn(choice.fallback)
    return choice.path


def check_score_option(score: str | None) -> None:
    """Refuse a ``--score`` that is not a box score name, in one line."""
    from scopepilot.vision.model_settings import SCORES

    if score is not None and score not in SCORES:
        fail(f"--score: must be one of {', '.join(SCORES)}, got '{score}'")


def _check_numbers(fps: float, hfov_deg: float) -> None:
    """Refuse a frame rate or field of view that would give NaN times or a degenerate camera.

    (Options with a range, such as ``--conf``, are checked by typer, NaN included.)
    """
    finite_option(fps, "--fps", positive=True)  # time_s = frame / fps
    # the pinhole focal length is (w/2) / tan(hfov/2): infinite at 0°, zero at 180°
    if not (math.isfinite(hfov_deg) and 0.0 < hfov_deg < 180.0):
        fail(f"--hfov: must be a finite angle between 0 and 180 degrees (exclusive), got {hfov_deg}")


def available_cores() -> int:
    """CPU cores this process may run on (its affinity mask, which containers restrict), at least 1."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # not Linux
        return max(1, os.cpu_count() or 1)


def _bounded_threads(threads: int | None) -> int:
    """``--threads``, at most the cores available (more only oversubscribe them; 10 000 stalls the machine)."""
    cores = available_cores()
    if threads is None:
        return min(2, cores)
    if threads > cores:
        warn(f"--threads {threads} is more than the {cores} CPU core(s) available; using {cores}")
        return cores
    return threads


def read_yaml_mapping(path: Path, where: str, what: str = "config") -> dict:
    """A YAML file that must hold a mapping (empty file: ``{}``); any flaw is one :func:`fail` line.

    ``where`` starts every message (``"--config c.yaml"``). Missing, a folder, unreadable, not
    UTF-8 (binary, UTF-16), invalid YAML and a top level other than a mapping are refused.
    """
    if not path.is_file():
        fail(f"{where}: file not found" if not path.exists() else f"{where}: is a folder, not a YAML file")
    try:
        data = load_yaml(path, what)
    except YamlFileError as exc:  # its message starts with the path, which `where` names already
        fail(f"{where}: {str(exc).removeprefix(f'{path}: ')}")
    if data is None:
        return {}
    if not isinstance(data, dict):
        fail(f"{where}: must be a YAML mapping (key: value lines), got {type(data).__name__}")
    return data


def _load_config(path: Path) -> dict:
    """The ``--config`` YAML as a mapping of known sections; any flaw is one line naming the file."""
    where = f"--config {path}"
    data = read_yaml_mapping(path, where)
    unknown = sorted(str(k) for k in data if k not in CONFIG_SECTIONS)
    if unknown:
        fail(f"{where}: unknown section(s) {', '.join(unknown)}; the sections are {', '.join(CONFIG_SECTIONS)}")
    return data


def _section(cfg_data: dict, name: str) -> object:
    """A config section; an empty one (``perception:`` alone) means the defaults."""
    value = cfg_data.get(name)
    return {} if value is None else value


def _parameters(cfg_data: dict, config: Path | None, otsu: bool, profile_options: dict[str, float | None],
                hold: float | None):
    """``(PerceptionConfig, SpaceVectorParams, TipTracks)`` from the config file, then the options over it."""
    from scopepilot.control.space_vector import SpaceVectorParams
    from scopepilot.vision import AlgorithmBConfig, PerceptionConfig
    from scopepilot.vision.tip_tracks import TipTrackConfig, TipTracks

    where = f"--config {config}: " if config is not None else ""
    try:
        perception = PerceptionConfig.model_validate(_section(cfg_data, "perception"))
    except ValidationError as err:
        fail(where + validation_message(err, prefix="perception."))
    if otsu:
        # --otsu starts from the configuration's setting, or the seed's (not a setting the model file carries)
        base = perception.algorithm_b or AlgorithmBConfig()
        perception = perception.model_copy(update={"algorithm_b": base.model_copy(update={"threshold": "otsu"})})
    try:
        sv = SpaceVectorParams.model_validate(_section(cfg_data, "space_vector"))
    except ValidationError as err:
        fail(where + validation_message(err, prefix="space_vector."))
    sv = _with_profile_options(sv, profile_options)
    try:
        track_cfg = TipTrackConfig.from_mapping(cfg_data.get("tracks"))
    except (TypeError, ValueError) as exc:  # TypeError: a key the dataclass lacks slipped through
        fail(where + str(exc))
    if hold is not None:
        try:
            track_cfg = TipTrackConfig.from_mapping(cfg_data.get("tracks"), hold_s=hold)
        except ValueError as exc:
            fail("--hold: " + str(exc).removeprefix("tracks.hold_s: "))
    return perception, sv, TipTracks(track_cfg)


def _scope(cfg_data: dict, config: Path | None):
    """The open loop's fixed scope state (``scope`` section); errors name the field."""
    from scopepilot.vision.tracker import OpenLoopScope

    try:
        return OpenLoopScope.model_validate(_section(cfg_data, "scope"))
    except ValidationError as err:
        fail((f"--config {config}: " if config is not None else "") + validation_message(err, prefix="scope."))


def _with_profile_options(sv, options: dict[str, float | None]):
    """``sv`` with the speed profile's fields given as ``--r``/``--R``/``--vmax``; errors name the option."""
    given = {k: v for k, v in options.items() if v is not None}
    if not given:
        return sv
    try:
        profile = type(sv.profile).model_validate({**sv.profile.model_dump(), **given})
    except ValidationError as err:
        rename = {k: PROFILE_OPTIONS[k] for k in given}
        # a model-level error (R not larger than r) concerns the radii given on the command line
        rename[""] = "/".join(PROFILE_OPTIONS[k] for k in ("r_px", "R_px") if k in given) or "space_vector.profile"
        fail(validation_message(err, prefix="space_vector.profile.", rename=rename))
    return sv.model_copy(update={"profile": profile})


def _camera(path: Path):
    """The ``--camera`` file's camera (a ``LensCamera`` when it distorts); any flaw is one line naming the field."""
    from scopepilot.runtime.setup import CameraFile

    data = read_yaml_mapping(path, f"--camera {path}", "camera")
    try:
        return CameraFile.model_validate(data).pinhole()
    except ValidationError as err:
        fail(f"--camera {path}: " + validation_message(err))
    except ValueError as err:
        fail(f"--camera {path}: {err}")


def _check_outputs(input: str, model: Path, config: Path | None, csv: Path, out: Path | None,
                   camera_file: Path | None = None) -> None:
    """Refuse, before any work, an output that is an input, a folder, read-only, or the other output."""
    from scopepilot.outputs import OutputError, check_output_file
    from scopepilot.vision.sources import input_files

    inputs = [*input_files(input), model, *([config] if config is not None else []),
              *([camera_file] if camera_file is not None else [])]
    try:
        check_output_file(csv, "--csv", inputs=inputs)
        if out is not None:
            check_output_file(out, "--out", inputs=inputs)
            if out.resolve() == csv.resolve():
                fail(f"--out: {out} is also the --csv file; give the video and the CSV different names")
            if out.suffix.lower() not in VIDEO_SUFFIXES:
                fail(f"--out: {out} is not a video file name; end it in {', '.join(VIDEO_SUFFIXES)}")
    except OutputError as exc:
        fail(str(exc))
