"""``scopepilot detect-eval``: precision, recall and mAP50 of a detector on a labelled data set.

Besides the per-class figures, an ONNX model is scored class-agnostically (every instrument
class one class) and through the pipeline ``scopepilot track --hold 0`` runs, frame by frame:
its tips and fused tracking point against the instrument boxes
(:mod:`scopepilot.vision.tip_metrics`), the figures that decide whether the robot follows
the instruments on real frames, where there are boxes but no tip points. Each figure gets a
bootstrap interval over the frames (:mod:`scopepilot.vision.bootstrap`), and ``--against``
sets a second model beside the first on the same frames, with paired intervals of the
differences.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from functools import partial
from pathlib import Path
from typing import TYPE_CHECKING, Callable, Iterator, Optional, Sequence

import typer
from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

from scopepilot.cli import detect_eval_report as view
from scopepilot.cli.app import app
from scopepilot.cli.errors import fail, warn
from scopepilot.cli.track import read_yaml_mapping

if TYPE_CHECKING:
    from scopepilot.vision import OnnxDetector
    from scopepilot.vision.bootstrap import EvalFrames
    from scopepilot.vision.pipeline import PerceptionConfig, TipPipeline
    from scopepilot.vision.tip_metrics import FrameTips
    from scopepilot.vision.tip_tracks import TipTracks


#: frame times of a folder as ``track`` gives them (its --fps default, frames/s); with --hold 0 no
#: tip is held, so the rate changes nothing, but the tracks are fed as ``track`` feeds them
FOLDER_FPS = 30.0


@app.command(
    "detect-eval",
    help=(
        "Score a tip detector on the validation split of an Ultralytics data.yaml and print precision, "
        "recall, mAP50 and mAP50-95. An .onnx model is scored through scopepilot's own ONNX Runtime "
        "path (letterbox, decoding, NMS: what `track` runs), decoded and scored as Ultralytics' validator "
        "does (every class above --conf a candidate, class-wise NMS, its AP definitions), so that its "
        "figures compare with the validator's and with published mAPs; --single-label and --agnostic "
        "score the one-class-per-box output the pipeline acts on. A .pt model goes through Ultralytics' "
        "validator (needs the 'train' extra). An .onnx model is also scored class-agnostically (AP50 with "
        "every class but --exclude-classes one class, one box per object) and through the pipeline "
        "`track --hold 0` runs on every frame (detector at --track-conf, Algorithm B, Eq. 14): instrument "
        "recall (boxes holding a tip, one tip per box, nearest box centre first), tip precision (tips "
        "inside an instrument box, edges included), false tips per frame, frames with instruments but no "
        "tip, and how often the fused point is nearer the instruments' centre than the image centre is. "
        "Each of these gets a 95 % interval from a moving-block bootstrap over the frames (--intervals, "
        "--block-frames); --against scores a second .onnx model on the same frames and gives the paired "
        "interval of each difference. --json writes every figure with the counts."
    ),
)
def detect_eval(
    data: Path = typer.Option(..., "--data", help="Ultralytics data.yaml."),
    model: Optional[str] = typer.Option(None, "--model", metavar="real|rendered|synthetic|PATH",
                                        help="Detector: 'real' (trained on real m2cai16 frames), 'rendered' "
                                             "(trained on renders; the default, so that a score keeps its meaning "
                                             "when the real-trained file is installed), 'synthetic', or a .onnx / "
                                             ".pt file."),
    split: str = typer.Option("val", "--split", help="Data split to score."),
    conf: float = typer.Option(0.001, "--conf", min=0.0, max=1.0, help="Confidence threshold (low for mAP)."),
    iou: Optional[float] = typer.Option(None, "--iou", min=0.01, max=1.0, help="NMS IoU threshold of every figure (track's --iou); default: the one the model file carries (0.5 for the real-trained model), else 0.7."),
    imgsz: int = typer.Option(320, "--imgsz", min=32, help="Input size for .pt models (px)."),
    agnostic: bool = typer.Option(False, "--agnostic", help="Class-agnostic NMS (one box per tip, as `track` runs) instead of the class-wise NMS of Ultralytics' validator."),
    single_label: bool = typer.Option(False, "--single-label", help="One class per box, the best (what the pipeline acts on), instead of every class above --conf as Ultralytics' validator decodes; --agnostic implies it."),
    exclude_classes: list[str] = typer.Option([], "--exclude-classes", help="Classes of the data file that are no instrument (names or ids, comma-separated or repeated; e.g. SpecimenBag): left out of the class-agnostic AP50 and of the tip figures, mAP50 by class keeps them."),
    json_out: Optional[Path] = typer.Option(None, "--json", help="Write every figure, with the numbers of frames and boxes, to this JSON file."),
    track_conf: float = typer.Option(0.25, "--track-conf", min=0.0, max=1.0, help="Detector confidence threshold of the tip figures (track's --conf)."),
    otsu: bool = typer.Option(False, "--otsu", help="Tip figures with Algorithm B's Otsu threshold (track's --otsu)."),
    score: Optional[str] = typer.Option(None, "--score", metavar="max|any", help="A box's confidence in the class-agnostic AP50 and the tip figures (track's --score): 'max' or 'any'; default: the one the model file carries, else 'max'. mAP50 ignores it (each class is scored on its own) unless --single-label or --agnostic."),
    config: Optional[Path] = typer.Option(None, "--config", help="track's --config YAML: its perception and tracks sections set the pipeline of the tip figures; tracks.hold_s is 0 whatever it says."),
    against: Optional[str] = typer.Option(None, "--against", metavar="real|rendered|synthetic|PATH", help="A second .onnx detector scored on the same frames with the same settings (each with its own file's NMS IoU and box score unless given): every figure of both, their difference, and the difference's paired 95 % interval (the same resamples for both, so what the two share cancels)."),
    intervals: int = typer.Option(1000, "--intervals", min=0, help="Resamples of the moving-block bootstrap over the frames (in file order) that puts a 95 % interval around mAP50, the class-agnostic AP50 and each tip figure: how far a figure could move on another stretch of the same video, not on another video. 0: none."),
    block_frames: int = typer.Option(10, "--block-frames", min=1, help="Consecutive frames per bootstrap block: neighbouring frames are near-copies, so they are resampled together (10 = 10 s at m2cai16's 1 frame/s)."),
) -> None:
    from scopepilot.cli.track import check_score_option, resolve_model_option
    from scopepilot.vision.bootstrap import eval_intervals, figures, paired_intervals
    from scopepilot.vision.evaluation import metrics_of_frames
    from scopepilot.vision.tip_metrics import summed

    check_score_option(score)
    model = resolve_model_option(model, default="rendered")
    if not data.is_file():
        fail(f"--data: data file '{data}' not found")
    splits = read_yaml_mapping(data, f"--data {data}", "data file")  # a binary or malformed file: one line, not a traceback
    if model.suffix != ".pt" and splits.get(split) is None:  # before a model is loaded, and named as the option
        have = [k for k in ("train", "val", "test") if splits.get(k) is not None]
        fail(f"--split: data file '{data}' has no '{split}' split; it has {', '.join(have) or 'none'}")
    if not model.is_file():
        fail(f"--model: model file '{model}' not found")
    data_names = _data_names(data)
    excluded = _excluded_names(exclude_classes, data_names)
    perception, tracks = _pipeline_settings(config, otsu)
    if against is not None:
        against = resolve_model_option(against, default="rendered", option="--against")
        if not against.is_file():
            fail(f"--against: model file '{against}' not found")
        if model.suffix.lower() != ".onnx" or against.suffix.lower() != ".onnx":
            fail("--against: both models must be .onnx files (scopepilot export): the comparison runs the tip pipeline on both")
    _check_json(json_out, [data, model, *([config] if config is not None else []), *([against] if against is not None else [])])
    agnostic_m = tips = spread = gap = other = None
    if model.suffix == ".pt":
        ran_iou = 0.7 if iou is None else iou  # Ultralytics' validator: a .pt carries no NMS setting
        ran_algorithm_b = ran_score = None  # nor does it run the tip pipeline
        m, per_class, names = _validate_pt(data, model, imgsz, conf, ran_iou), {}, []
        warn("the class-agnostic AP50, the tip figures and their intervals need an .onnx model (scopepilot export)")
    else:
        load = partial(_load_onnx, data=data, conf=conf, iou=iou, agnostic=agnostic, single_label=single_label, score=score,
                       track_conf=track_conf, perception=perception)
        run = load(model, "--model")
        other = load(against, "--against") if against is not None else None  # a bad file fails before the work
        score_run = partial(_scored, data=data, split=split, tracks=tracks, data_names=data_names, excluded=excluded)
        cols = [TextColumn("[bold]detect-eval {task.description}"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn()]
        with Progress(*cols, console=Console(stderr=True)) as progress:
            run = score_run(run, progress=progress)
            if other is not None:
                other = score_run(other, progress=progress, label="against ")
            if intervals:
                task = progress.add_task("intervals", total=None)
                if other is None:
                    spread = eval_intervals(run.frames, intervals, block_frames)
                else:
                    spread, gap = paired_intervals(run.frames, other.frames, intervals, block_frames)
                progress.update(task, completed=1, total=1)
        res, agnostic_m, tips = metrics_of_frames(run.frames.matches), metrics_of_frames(run.frames.agnostic), summed(run.frames.counts)
        m, per_class, names = res.as_dict(), res.class_map50, list(run.detector.class_names)
        ran_iou, ran_algorithm_b, ran_score = run.detector.iou, run.pipeline.algorithm_b, run.pipeline.detector.score
    view.print_detection(f"{model.name} on {data} ({split})", m, per_class, names)
    if agnostic_m is not None and tips is not None:
        view.print_agnostic(agnostic_m, excluded)
        view.print_tips(tips)
    if spread is not None:
        view.print_intervals(spread)
    if other is not None:  # both models' figures, once for the table and the JSON
        mine, theirs = figures(run.frames), figures(other.frames)
        view.print_against(run, mine, other, theirs, gap)
    if json_out is not None:
        doc = view.report(model, data, split, m, per_class, names, agnostic_m, excluded, tips, track_conf, perception, tracks,
                          ran_iou, ran_algorithm_b, ran_score)
        doc["intervals"] = None if spread is None else spread.as_dict()
        if other is not None:
            doc["against"] = view.against_report(mine, other, theirs, gap)
        view.write_json(json_out, doc)


def _onnx_detector(model: Path, option: str = "--model", **options):
    """The ONNX detector of the mAP figures; a model that does not load is one line naming ``option``."""
    from scopepilot.vision import ModelLoadError, OnnxDetector

    try:
        return OnnxDetector(model, **options)
    except ModelLoadError as exc:
        fail(f"{option}: {exc}")


def _progress(progress: Progress, what: str) -> Callable[[int, int], None]:
    """An ``on_image`` callback driving a new progress task named ``what``."""
    task = progress.add_task(what, total=None)
    return lambda i, n: progress.update(task, completed=i, total=n)


def _data_names(data: Path) -> list[str]:
    from scopepilot.vision.evaluation import data_class_names

    try:
        return data_class_names(data)
    except (AttributeError, TypeError, ValueError) as exc:  # names that are no list, or ids that are no numbers
        fail(f"--data {data}: its names cannot be read as class names ({exc})")


def _excluded_names(specs: Sequence[str], names: Sequence[str]) -> list[str]:
    """The class names ``--exclude-classes`` gives (names, case-insensitive, or ids of ``names``)."""
    out: list[str] = []
    for item in (part.strip() for spec in specs for part in spec.split(",")):
        if not item:
            continue
        if item.isdigit() and int(item) < len(names):
            name = names[int(item)]
        else:
            found = [n for n in names if n.casefold() == item.casefold()]
            if not found:
                fail(f"--exclude-classes: '{item}' is no class of the data file; its classes are "
                     + ", ".join(f"{i} {n}" for i, n in enumerate(names)))
            name = found[0]
        if name not in out:
            out.append(name)
    return out


def _pipeline_settings(config: Path | None, otsu: bool) -> tuple["PerceptionConfig", "TipTracks"]:
    """Perception and tip tracks as ``track --hold 0 [--otsu] [--config C]`` builds them."""
    from scopepilot.cli.track import _load_config, _parameters

    cfg_data = _load_config(config) if config is not None else {}
    perception, _, tracks = _parameters(cfg_data, config, otsu, {}, hold=0.0)
    return perception, tracks


def _track_pipeline(model: Path, conf: float, iou: float, perception: "PerceptionConfig", score: str | None,
                    option: str = "--model") -> "TipPipeline":
    """The pipeline ``track`` runs: its detector (class-agnostic NMS, one class per box) and ``perception``."""
    from scopepilot.cli.track import available_cores
    from scopepilot.vision import ModelLoadError, TipPipeline, load_detector

    try:
        detector = load_detector(model, conf=conf, iou=iou, threads=min(2, available_cores()), agnostic=True, score=score)
    except ModelLoadError as exc:
        fail(f"{option}: {exc}")
    return TipPipeline(detector, perception)


def pipeline_frames(files: Sequence[Path], pipeline: "TipPipeline", tracks: "TipTracks", data_names: Sequence[str],
                    excluded: Sequence[str] = (), on_image: Callable[[int, int], None] | None = None
                    ) -> Iterator["FrameTips"]:
    """Each image's tips and fused point as ``track --hold 0`` writes them, with its instrument boxes.

    The tips are every row the track CSV holds for the frame (``u_px, v_px``: one Algorithm B
    barycenter per detection, before the tracks merge duplicates); the fused point is its
    ``track_u_px, track_v_px`` (Eq. 14 over the tips the tracks return). Boxes of the
    ``excluded`` class names are no instruments and are dropped.

    Raises
    ------
    ValueError
        For an image that cannot be read.
    """
    import numpy as np

    from scopepilot.vision.evaluation import read_image, read_yolo_labels
    from scopepilot.vision.tip_metrics import FrameTips
    from scopepilot.vision.tracker import carry_tips

    tracks.reset()
    for n, f in enumerate(files):
        img = read_image(f)
        h, w = img.shape[:2]
        cls, boxes = read_yolo_labels(f, w, h)
        instrument = np.array([not (c < len(data_names) and data_names[c] in excluded) for c in cls], bool)
        result = carry_tips(pipeline.process(img), tracks, n / FOLDER_FPS)
        tp = result.tracking_point
        yield FrameTips(
            tips_uv=np.array([[t.u, t.v] for t in result.tips], float).reshape(-1, 2),
            fused_uv=None if tp is None else np.array([tp.u, tp.v]),
            boxes_xyxy=boxes[instrument.reshape(-1)],
            image_centre=(w / 2, h / 2),  # track's principal point (PinholeCamera.from_hfov)
        )
        if on_image is not None:
            on_image(n + 1, len(files))


@dataclass(frozen=True)
class OnnxRun:
    """One .onnx model loaded three ways (validator decoding, class-agnostic, the tip pipeline); then its results."""

    model: Path
    detector: "OnnxDetector"
    agnostic: "OnnxDetector"
    pipeline: "TipPipeline"
    frames: "EvalFrames | None" = None


def _load_onnx(model: Path, option: str, *, data: Path, conf: float, iou: float | None, agnostic: bool, single_label: bool,
               score: str | None, track_conf: float, perception: "PerceptionConfig") -> OnnxRun:
    """``model`` loaded for the three scorings; a file that does not load is one line naming ``option``."""
    from scopepilot.vision.evaluation import class_names_match

    det = _onnx_detector(model, option, conf=conf, iou=iou, agnostic=agnostic, multi_label=not (agnostic or single_label),
                         score=score)
    names = class_names_match(det, data)
    if names is not None:
        warn(f"data classes {list(names)} differ from {model.name}'s {list(det.class_names)}")
    # one box per object for the class-agnostic figure; --agnostic already decodes that way
    det_agnostic = det if agnostic else _onnx_detector(model, option, conf=conf, iou=iou, agnostic=True, score=score)
    return OnnxRun(model, det, det_agnostic, _track_pipeline(model, track_conf, det.iou, perception, score, option))


def _scored(run: OnnxRun, *, data: Path, split: str, tracks: "TipTracks", data_names: Sequence[str],
            excluded: Sequence[str], progress: Progress, label: str = "") -> OnnxRun:
    """``run`` scored three ways over the same frames: class by class, class-agnostically, and by its tips."""
    from scopepilot.vision.bootstrap import EvalFrames
    from scopepilot.vision.evaluation import class_agnostic_matches, detector_matches, split_images
    from scopepilot.vision.tip_metrics import count_frame

    try:
        matches = detector_matches(run.detector, data, split, on_image=_progress(progress, label + "mAP"))
        agnostic = class_agnostic_matches(run.agnostic, data, split, excluded, on_image=_progress(progress, label + "agnostic"))
        counts = [count_frame(f) for f in pipeline_frames(split_images(data, split), run.pipeline, tracks, data_names, excluded,
                                                           on_image=_progress(progress, label + "tips"))]
    except ValueError as exc:
        fail(str(exc))
    return replace(run, frames=EvalFrames(matches, agnostic, counts))


def _check_json(path: Path | None, inputs: list[Path]) -> None:
    """Refuse, before any work, a --json path that is an input, a folder or unwritable."""
    from scopepilot.outputs import OutputError, check_output_file

    if path is None:
        return
    try:
        check_output_file(path, "--json", inputs=inputs)
    except OutputError as exc:
        fail(str(exc))


def _validate_pt(data: Path, model: Path, imgsz: int, conf: float, iou: float) -> dict[str, float]:
    """Ultralytics' validator on a .pt model; a missing training extra is one error line."""
    from scopepilot.vision.ultralytics_detector import validate

    try:
        return validate(data, model, imgsz=imgsz, conf=conf, iou=iou)
    except (ImportError, RuntimeError) as exc:
        fail(str(exc))
