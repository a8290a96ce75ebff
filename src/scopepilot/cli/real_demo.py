"""``scopepilot real-demo``: ``track`` on one real video's frames, played as a stop-motion clip, on one page.

The m2cai16-tool-locations frames (``JPEGImages/vNN_FFFFFF.jpg``: video NN, frame FFFFFF of the
25 frames/s recording, a few seconds apart) are joined into a short MP4 at ``--fps``, each at
its own size, and that MP4 goes through what ``scopepilot track`` runs (its source, pipeline,
tip tracks, CSV and annotated video). With ``--labels`` the page also gives ``detect-eval``'s
pipeline figures (:mod:`scopepilot.vision.tip_metrics`), counted from the CSV written.

[R] The tips are not held between frames (``--hold 0``, as ``detect-eval`` scores): consecutive
frames are seconds apart in the recording, so a held tip would follow an instrument that has
since moved.
"""

from __future__ import annotations

import contextlib
import csv
import html
import json
import math
import os
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterator, Optional, Sequence

import cv2
import numpy as np
import typer
from rich.console import Console
from rich.markup import escape

from scopepilot.cli.app import app
from scopepilot.cli.errors import fail, finite_option, warn
from scopepilot.vision.licence import M2CAI16_FRAMES_LICENCE
from scopepilot.vision.model_names import MODEL_HELP, MODEL_METAVAR

console = Console(stderr=True, soft_wrap=True)

#: frame numbers in the file names count frames of the original recordings, at 25 frames/s
RECORDING_FPS = 25.0
#: track's --hfov default (degrees): the bearings of the open-loop command
HFOV_DEG = 70.0
#: labelled classes that are no instrument: a tracker must not follow a retrieval bag
NOT_INSTRUMENTS = frozenset({"specimenbag"})
#: what a real-demo writes into --out (removed before a run; other files are kept)
#: the stills tiled, with the ground-truth boxes drawn (the docs show it)
MOSAIC = "mosaic.png"
FILES = ("frames.mp4", "frames.csv", "tips.csv", "annotated.mp4", "annotated.webm", "metrics.json", "index.html",
         MOSAIC)
STILLS = "still*.png"
GROUND_TRUTH_BGR = (0, 255, 255)  # yellow: the overlay draws detections in its class colours
#: OpenCV's codec per container, as render/annotate.py writes the vision loop's videos
CODECS = {".mp4": "mp4v", ".webm": "VP80"}
EXIT_INTERRUPTED = 130
#: the pipeline figures of the page: (key of TipMetrics, label, numerator, denominator)
FIGURES = (
    ("instrument_recall", "instrument recall", "boxes_with_tip", "boxes"),
    ("tip_precision", "tip precision", "tips_in_box", "tips"),
    ("false_tips_per_frame", "false tips / frame", "false_tips", "frames"),
    ("frames_with_instruments_no_tip_share", "frames with instruments, no tip", "frames_with_instruments_no_tip",
     "frames_with_instruments"),
    ("frames_with_instruments_no_tip_on_instrument_share", "frames with instruments, no tip on one",
     "frames_with_instruments_no_tip_on_instrument", "frames_with_instruments"),
    ("fused_nearer_share", "fused point nearer the instruments than the image centre", "frames_fused_nearer",
     "frames_fused_compared"),
)


@dataclass
class DemoRun:
    """What one real-demo computed, for the page and ``metrics.json``."""

    video: str
    images: list[Path]
    size: tuple[int, int]
    fps: float
    model: Path
    model_licence: str | None
    fallback: str | None
    labels: Path | None = None
    labelled: int = 0
    metrics: object = None  # TipMetrics when labels were given
    frames_with_tips: int = 0
    bad_frames: int = 0
    track_fps: float = 0.0
    n_stills: int = 4
    stills: list[tuple[str, int]] = field(default_factory=list)  # (file name, frame index)
    webm: bool = False


@app.command(
    "real-demo",
    help=(
        "The perception on real laparoscopic frames: one video's frames of m2cai16-tool-locations "
        "(--frames DIR holding JPEGImages/vNN_FFFFFF.jpg, --video vNN) become a stop-motion MP4 "
        "(frames.mp4, --fps frames/s, each frame at its own size), which runs through what `scopepilot "
        "track` runs with the default detector (the one trained on real frames; the render-trained one, "
        "with a warning, while it is not installed): annotated.mp4 (and annotated.webm for browsers), "
        "tips.csv. Tips are not held between frames (--hold 0, as detect-eval scores): the frames are "
        "seconds apart in the recording. With --labels (a YOLO label folder such as runs/m2cai/labels/val, "
        "or the VOC Annotations folder) the page gives detect-eval's pipeline figures, counted from "
        "tips.csv against the instrument boxes (SpecimenBag is no instrument). Writes index.html, "
        "still.png and a few more annotated stills, mosaic.png (the stills tiled, with the labelled boxes in "
        "yellow when --labels is given), frames.csv (the source file of each frame) and "
        "metrics.json into --out. The frames are CC BY-NC-SA 4.0 (non-commercial research, share-alike): "
        "so is what is made from them, and the page says so. Example: scopepilot real-demo --frames "
        "../shared/data/m2cai16-tool-locations --video v07 --out runs/real-demo"
    ),
)
def real_demo(
    frames: Path = typer.Option(..., "--frames", help="Folder of the frames: JPEGImages/ inside it, or the images themselves."),
    video: str = typer.Option(..., "--video", help="Which video: vNN (v07) or NN."),
    out: Path = typer.Option(Path("runs/real-demo"), "--out", "-o", help="Output folder."),
    labels: Optional[Path] = typer.Option(None, "--labels", help="Instrument boxes: a YOLO label folder (vNN_FFFFFF.txt) or a VOC folder (vNN_FFFFFF.xml, or Annotations/ inside it)."),
    model: Optional[str] = typer.Option(None, "--model", "-m", metavar=MODEL_METAVAR,
                                        help=MODEL_HELP + " Default: real (rendered while the real-trained file is not installed)."),
    fps: float = typer.Option(5.0, "--fps", help="Frames per second of the stop-motion clip (> 0)."),
    max_frames: Optional[int] = typer.Option(None, "--max-frames", min=1, help="Only the first N frames of the video."),
    stills: int = typer.Option(4, "--stills", min=1, max=12, help="Annotated stills on the page (still.png the frame with the most tips on instruments, the others spread over the clip)."),
    conf: float = typer.Option(0.25, "--conf", min=0.0, max=1.0, help="Detector confidence threshold (track's --conf)."),
    config: Optional[Path] = typer.Option(None, "--config", help="track's --config YAML (perception, space_vector, tracks); tracks.hold_s is 0 whatever it says."),
) -> None:
    from scopepilot.cli.track import _load_config, _parameters, resolve_model_option

    finite_option(fps, "--fps", positive=True)
    video_id = _video_id(video)
    images = _select_frames(frames, video_id, max_frames)
    size = _common_size(images)
    boxes = _read_labels(labels, images) if labels is not None else None
    cfg_data = _load_config(config) if config is not None else {}
    perception, sv, tracks = _parameters(cfg_data, config, False, {}, hold=0.0)
    model_path = resolve_model_option(model)
    _check_out(out, [frames, *([labels] if labels else []), model_path, *([config] if config else [])])
    pipeline = _pipeline(model_path, conf, perception)
    run = DemoRun(video_id, images, size, fps, model_path, _model_licence(pipeline), _fallback(model),
                  labels=labels, n_stills=stills)
    _run_locked(out, run, pipeline, sv, tracks, boxes)
    print(f"page: {out / 'index.html'}")


def _video_id(video: str) -> str:
    """``vNN`` from ``vNN``, ``VNN`` or ``NN``; anything else is one error line."""
    m = re.fullmatch(r"[vV]?(\d{1,2})", video.strip())
    if m is None:
        fail(f"--video: '{video}' is not a video id; give vNN (e.g. v07) or NN")
    return f"v{int(m.group(1)):02d}"


def _frame_number(path: Path) -> int:
    """FFFFFF of ``vNN_FFFFFF.jpg``: the frame of the 25 frames/s recording."""
    return int(path.stem.split("_", 1)[1])


def _select_frames(frames: Path, video_id: str, max_frames: int | None) -> list[Path]:
    """The video's images ``vNN_FFFFFF.*``, in recording order; none is one line listing the videos there."""
    from scopepilot.vision.sources import IMAGE_SUFFIXES

    if not frames.is_dir():
        fail(f"--frames: {frames} is not a folder; give the data set's folder (holding JPEGImages/) or its image folder")
    folder = frames / "JPEGImages" if (frames / "JPEGImages").is_dir() else frames
    pattern = re.compile(r"(v\d{2})_\d+")
    found = [p for p in folder.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES and pattern.fullmatch(p.stem)]
    mine = sorted((p for p in found if p.stem.startswith(video_id + "_")), key=_frame_number)
    if not mine:
        videos = sorted({pattern.fullmatch(p.stem).group(1) for p in found})
        fail(f"--video {video_id}: no frame {video_id}_FFFFFF.jpg in {folder}; "
             + (f"it holds {', '.join(videos)}" if videos else "it holds no vNN_FFFFFF image"))
    return mine[:max_frames] if max_frames else mine


def _common_size(images: Sequence[Path]) -> tuple[int, int]:
    """The frames' (width, height) (px): one video has one size, and an MP4 holds one."""
    from scopepilot.datasets.image_size import image_size
    from scopepilot.datasets.records import DatasetError

    try:
        sizes = {p: image_size(p) for p in images}
    except DatasetError as exc:
        fail(f"--frames: {exc}")
    first = sizes[images[0]]
    other = next((p for p, s in sizes.items() if s != first), None)
    if other is not None:
        w, h = sizes[other]
        fail(f"--frames: {other.name} is {w}x{h} px but {images[0].name} is {first[0]}x{first[1]} px; "
             "one video's frames must share a size")
    return first


def _read_labels(labels: Path, images: Sequence[Path]) -> list[np.ndarray | None]:
    """Each frame's instrument boxes ``(M, 4)`` xyxy (px) from a YOLO or VOC folder; ``None`` where unlabelled."""
    from scopepilot.datasets.records import DatasetError

    if not labels.is_dir():
        fail(f"--labels: {labels} is not a folder of label files (YOLO .txt or VOC .xml)")
    folder = labels / "Annotations" if (labels / "Annotations").is_dir() else labels
    xml = any((folder / f"{p.stem}.xml").is_file() for p in images)
    if not xml and not any((folder / f"{p.stem}.txt").is_file() for p in images):
        fail(f"--labels: {folder} holds no label file of {images[0].stem.split('_')[0]} "
             f"({images[0].stem}.xml or .txt); give the folder of this video's labels")
    try:
        return [_voc_boxes(folder, p) if xml else _yolo_boxes(folder, p) for p in images]
    except DatasetError as exc:
        fail(f"--labels: {exc}")


def _instrument_boxes(boxes, width: int, height: int) -> np.ndarray:
    """Boxes of instruments only, clipped to the frame (as the import clips them) as ``(M, 4)`` xyxy px."""
    from scopepilot.datasets.boxes import clip_box

    kept = []
    for box in boxes:
        if box.cls.casefold() in NOT_INSTRUMENTS:
            continue
        clipped, _ = clip_box(box, width, height)
        if clipped is not None:
            kept.append((clipped.x0, clipped.y0, clipped.x1, clipped.y1))
    return np.array(kept, dtype=float).reshape(-1, 4)


def _voc_boxes(folder: Path, image: Path) -> np.ndarray | None:
    """The instrument boxes of ``image``'s VOC file, ``None`` when it has none."""
    from scopepilot.datasets.voc import read_frame

    xml = folder / f"{image.stem}.xml"
    if not xml.is_file():
        return None
    frame = read_frame(xml, image.parent)
    return _instrument_boxes(frame.boxes, frame.width, frame.height)


def _yolo_boxes(folder: Path, image: Path) -> np.ndarray | None:
    """The instrument boxes of ``image``'s YOLO file (normalised to its size), ``None`` when it has none.

    An empty file is a frame without instruments (the import writes one for such a frame).
    """
    from scopepilot.datasets.image_size import image_size
    from scopepilot.datasets.yolo import read_labels

    txt = folder / f"{image.stem}.txt"
    if not txt.is_file():
        return None
    width, height = image_size(image)
    return _instrument_boxes(read_labels(txt, width, height, _yolo_names(folder)), width, height)


def _yolo_names(folder: Path) -> list[str] | None:
    """Class names of a YOLO label folder: the data.yaml of its set (``labels/val`` → the set's root)."""
    from scopepilot.datasets.yolo import class_names

    for root in (folder, folder.parent, folder.parent.parent):
        names = class_names(root)
        if names is not None:
            return names
    return None


def _check_out(out: Path, inputs: list[Path]) -> None:
    """Refuse, before any work, an --out that is a file, read-only, or an input (or inside one)."""
    from scopepilot.outputs import OutputError, check_output_dir

    try:
        check_output_dir(out, "--out", inputs=inputs)
    except OutputError as exc:
        fail(str(exc))


def _pipeline(model_path: Path, conf: float, perception):
    """The detector and pipeline ``track`` builds (class-agnostic NMS); a bad model is one line."""
    from scopepilot.cli.track import _bounded_threads
    from scopepilot.vision import ModelLoadError, TipPipeline, load_detector

    try:
        detector = load_detector(model_path, conf=conf, threads=_bounded_threads(None), agnostic=True)
    except ModelLoadError as exc:
        fail(f"--model: {exc}")
    return TipPipeline(detector, perception)


def _model_licence(pipeline) -> str | None:
    from scopepilot.vision.licence import detector_data_licence

    return detector_data_licence(pipeline.detector)


def _fallback(model: str | None) -> str | None:
    """The fallback note when the default fell back to the rendered model (the page repeats it)."""
    from scopepilot.vision.model_names import resolve_model

    return resolve_model(None, "real").fallback if model is None else None


def _run_locked(out: Path, run: DemoRun, pipeline, sv, tracks, boxes) -> None:
    """Every output, under the folder's lock; Ctrl-C or SIGTERM removes what is half-written and exits 130."""
    from scopepilot.outputs import OutputError, OutputLock, sigterm_as_interrupt

    try:
        with OutputLock(out), sigterm_as_interrupt():
            _clear(out)
            _make(out, run, pipeline, sv, tracks, boxes)
    except OutputError as exc:
        fail(str(exc))
    except KeyboardInterrupt:
        fail(f"interrupted; {out} holds the files finished so far, no page", code=EXIT_INTERRUPTED)
    except (OSError, RuntimeError) as exc:  # a full disk, a video OpenCV cannot write
        fail(f"--out: {exc}", code=1)


def _clear(out: Path) -> None:
    """Remove what an earlier real-demo wrote, so that no stale still or page outlives this run."""
    for path in [*(out / n for n in FILES), *out.glob(STILLS)]:
        with contextlib.suppress(FileNotFoundError):
            path.unlink()


def _make(out: Path, run: DemoRun, pipeline, sv, tracks, boxes) -> None:
    """frames.mp4 → track → annotated video, stills, figures, metrics.json, and the page last."""
    from scopepilot.outputs import atomic_write_text

    clip = out / "frames.mp4"
    console.print(escape(f"{run.video}: {len(run.images)} frames at {run.fps:g} frames/s → {clip}"))
    _write_clip(run.images, clip, run.fps, run.size)
    atomic_write_text(out / "frames.csv", _frames_csv(run.images))
    _track(clip, out, run, pipeline, sv, tracks)
    rows = csv_frames(out / "tips.csv")
    if boxes is not None:
        run.labelled = sum(b is not None for b in boxes)
        run.metrics = csv_tip_metrics(rows, boxes, run.size)
    picks = pick_stills(rows, boxes, run.n_stills)
    run.stills = [(_still_name(k), i) for k, i in enumerate(picks)]
    run.webm, still_images = _derive_media(out / "annotated.mp4", out / "annotated.webm", _annotated_index(rows),
                                           {i: out / name for name, i in run.stills}, run.fps)
    _write_mosaic(out / MOSAIC, [(still_images[i], None if boxes is None else boxes[i])
                                 for _, i in run.stills if i in still_images])
    atomic_write_text(out / "metrics.json", json.dumps(_metrics_json(run), indent=2, allow_nan=False) + "\n")
    atomic_write_text(out / "index.html", page_html(run))


@contextlib.contextmanager
def _staged(path: Path) -> Iterator[Path]:
    """A hidden path beside ``path`` with its suffix (OpenCV picks the container by it), renamed onto it on success.

    A failure or an interrupt half-way removes it: a video without its index, or a CSV cut
    mid-row, never takes the final name.
    """
    from scopepilot.outputs import partial_path

    tmp = partial_path(path)
    try:
        yield tmp
        os.replace(tmp, path)
    finally:
        with contextlib.suppress(FileNotFoundError):
            tmp.unlink()


def _video_writer(path: Path, fps: float, size: tuple[int, int]) -> cv2.VideoWriter | None:
    """An OpenCV writer with the codec of ``path``'s suffix, ``None`` when this OpenCV cannot write it."""
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*CODECS[path.suffix]), fps, size)
    return writer if writer.isOpened() else None


def _write_clip(images: Sequence[Path], path: Path, fps: float, size: tuple[int, int]) -> None:
    """The frames, in order and at their own ``size`` (w, h px), as an MP4 at ``fps`` frames/s (a stop-motion clip)."""
    from scopepilot.vision.evaluation import read_image

    with _staged(path) as tmp:
        writer = _video_writer(tmp, fps, size)
        if writer is None:
            raise RuntimeError(f"OpenCV cannot write {path} (mp4v codec missing?)")
        try:
            for image in images:
                writer.write(read_image(image))
        except ValueError as exc:  # a header that reads but a body that does not decode
            fail(f"--frames: {exc}")
        finally:
            writer.release()  # only release() writes the index players need


def _frames_csv(images: Sequence[Path]) -> str:
    """``frame, file, recording_time_s``: which image each clip frame is, and when it was recorded."""
    lines = ["frame,file,recording_time_s"]
    lines += [f"{i},{p.name},{_frame_number(p) / RECORDING_FPS:.2f}" for i, p in enumerate(images)]
    return "\n".join(lines) + "\n"


def _track(clip: Path, out: Path, run: DemoRun, pipeline, sv, tracks) -> None:
    """``scopepilot track CLIP --hold 0 --out annotated.mp4 --csv tips.csv``, through the same functions."""
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

    from scopepilot.vision.sources import open_source
    from scopepilot.vision.tracker import run_track

    source = open_source(str(clip), fps=run.fps)
    columns = [TextColumn("[bold]track"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn()]
    with _staged(out / "tips.csv") as csv_tmp, _staged(out / "annotated.mp4") as video_tmp, \
            Progress(*columns, console=console, transient=True) as progress:
        task = progress.add_task("frames", total=source.n_frames)
        summary = run_track(source, pipeline, csv_tmp, video_tmp, sv, math.radians(HFOV_DEG), "fused",
                            on_frame=lambda i: progress.advance(task), tracks=tracks)
    run.frames_with_tips, run.bad_frames, run.track_fps = summary.frames_with_tips, summary.bad_frames, summary.fps
    console.print(escape(f"track: {summary.frames} frames, {summary.frames_with_tips} with tips, "
                         f"{summary.fps:.1f} frames/s → {out / 'tips.csv'}, {out / 'annotated.mp4'}"))


@dataclass(frozen=True)
class CsvFrame:
    """One frame of a track CSV: its tips (the rows' ``u_px, v_px``), fused point and status."""

    tips_uv: np.ndarray
    fused_uv: np.ndarray | None
    status: str


def csv_frames(path: Path) -> list[CsvFrame]:
    """The frames of a ``scopepilot track`` CSV, in frame order (frames are numbered 0 … N−1)."""
    tips: dict[int, list[tuple[float, float]]] = {}
    fused: dict[int, np.ndarray | None] = {}
    status: dict[int, str] = {}
    with open(path, newline="") as fh:
        for row in csv.DictReader(fh):
            i = int(row["frame"])
            tips.setdefault(i, [])
            if int(row["n_tips"]):
                tips[i].append((float(row["u_px"]), float(row["v_px"])))
            fused[i] = np.array([float(row["track_u_px"]), float(row["track_v_px"])]) if row["track_u_px"] else None
            status[i] = row["status"]
    return [CsvFrame(np.array(tips[i], float).reshape(-1, 2), fused[i], status[i]) for i in sorted(tips)]


def csv_tip_metrics(rows: Sequence[CsvFrame], boxes: Sequence[np.ndarray | None], size: tuple[int, int]):
    """detect-eval's pipeline figures of the CSV's frames against their boxes; unlabelled frames are left out."""
    from scopepilot.vision.tip_metrics import FrameTips, tip_metrics

    centre = (size[0] / 2, size[1] / 2)  # track's principal point (PinholeCamera.from_hfov)
    return tip_metrics(FrameTips(r.tips_uv, r.fused_uv, b, centre) for r, b in zip(rows, boxes) if b is not None)


def _on_instruments(row: CsvFrame, boxes: np.ndarray | None) -> int:
    """Tips of the frame inside an instrument box (all its tips when it has no labels)."""
    from scopepilot.vision.tip_metrics import tips_inside

    if boxes is None:
        return len(row.tips_uv)
    return int(tips_inside(row.tips_uv, boxes).any(axis=1).sum())


def pick_stills(rows: Sequence[CsvFrame], boxes: Sequence[np.ndarray | None] | None, count: int) -> list[int]:
    """Frame indices of the stills: first the one with the most tips on instruments, then ``count − 1`` spread.

    Only frames in the annotated video count (a bad frame has none). The best frame is the
    earliest with the most tips inside instrument boxes (the most tips without labels), a
    fused point breaking ties: the still that shows what the pipeline does.
    """
    cands = [i for i, r in enumerate(rows) if not r.status.startswith("bad_frame")]
    if not cands:
        return []
    labels = boxes if boxes is not None else [None] * len(rows)
    best = max(cands, key=lambda i: (_on_instruments(rows[i], labels[i]), rows[i].fused_uv is not None, -i))
    others = [i for i in cands if i != best]
    # count − 1 points inside the clip (not its first and last frames), taken from the other frames
    spread = {others[int(round(x))] for x in np.linspace(0, len(others) - 1, count + 1)[1:-1]} if others else set()
    return [best, *sorted(spread)]


def _still_name(k: int) -> str:
    return "still.png" if k == 0 else f"still_{k}.png"


def _write_mosaic(path: Path, stills: Sequence[tuple[np.ndarray, np.ndarray | None]]) -> None:
    """The stills (annotated BGR frames) side by side, each with its ground-truth instrument boxes in yellow over
    what the pipeline drew.

    A reader then sees at a glance which tips fall inside a labelled working end and which do
    not (the caller leaves out a frame ``track`` could not read: it has no still).
    """
    from scopepilot.render.dataset import mosaic

    tiles = []
    for still, boxes in stills:
        image = still.copy()  # the still itself stays as written
        for x0, y0, x1, y1 in ([] if boxes is None else boxes):
            cv2.rectangle(image, (int(round(x0)), int(round(y0))), (int(round(x1)), int(round(y1))), GROUND_TRUTH_BGR, 2)
        tiles.append(image)
    if tiles:
        _write_png(path, mosaic(tiles, columns=min(4, len(tiles)), tile_width=480))


def _annotated_index(rows: Sequence[CsvFrame]) -> dict[int, int]:
    """Frame index → its index in annotated.mp4, which skips the bad frames (run_track draws none for them)."""
    good = [i for i, r in enumerate(rows) if not r.status.startswith("bad_frame")]
    return {f: k for k, f in enumerate(good)}


def _write_png(path: Path, image: np.ndarray) -> None:
    from scopepilot.outputs import atomic_path

    ok, buf = cv2.imencode(".png", image)
    if not ok:
        raise RuntimeError(f"OpenCV cannot encode {path.name}")
    with atomic_path(path) as tmp:
        tmp.write_bytes(buf.tobytes())


def _derive_media(annotated: Path, webm: Path, index: dict[int, int], stills: dict[int, Path],
                  fps: float) -> tuple[bool, dict[int, np.ndarray]]:
    """The stills and the WebM copy (VP8, which browsers play; mp4v they do not), in one pass over annotated.mp4.

    Returns whether the WebM was written (``False`` where this OpenCV has no VP8 encoder: the
    page then offers the MP4 alone), and the stills' images by frame index (for the mosaic,
    without reading the PNGs back).
    """
    by_annotated = {index[f]: f for f in stills if f in index}
    wanted = {k: stills[f] for k, f in by_annotated.items()}
    taken: dict[int, np.ndarray] = {}
    cap = cv2.VideoCapture(str(annotated))
    try:
        with _staged(webm) as tmp:
            written = _copy_frames(cap, tmp, wanted, fps, taken)
            if not written:
                raise _NoWebm
    except _NoWebm:
        warn(f"no {webm.name}: this OpenCV cannot write VP8 WebM; the page links the MP4")
        written = False
    finally:
        cap.release()
    return written, {by_annotated[k]: image for k, image in taken.items()}


def _copy_frames(cap: cv2.VideoCapture, webm_tmp: Path, wanted: dict[int, Path], fps: float,
                 taken: dict[int, np.ndarray]) -> bool:
    """Every frame of ``cap`` into a VP8 WebM (when OpenCV can) and frame ``k`` into ``wanted[k]`` as PNG (and
    into ``taken[k]``)."""
    writer = None
    ok, image = cap.read()
    if ok:
        writer = _video_writer(webm_tmp, fps, (image.shape[1], image.shape[0]))
    try:
        k = 0
        while ok:
            if writer is not None:
                writer.write(image)
            if k in wanted:
                _write_png(wanted[k], image)
                taken[k] = image
            ok, image = cap.read()
            k += 1
    finally:
        if writer is not None:
            writer.release()
    return writer is not None


class _NoWebm(Exception):
    """No VP8 writer: leave the staged file out, keep the stills."""


def _figures(metrics) -> list[dict]:
    """The page's figures: key, label, value (NaN when nothing was counted) and its counts."""
    d = metrics.as_dict()
    return [{"key": key, "label": label, "value": getattr(metrics, key), "count": f"{d[num]}/{d[den]}"}
            for key, label, num, den in FIGURES]


def _metrics_json(run: DemoRun) -> dict:
    """Everything the page states, JSON-ready (a NaN share as ``null``)."""
    return {
        "video": run.video, "frames": len(run.images), "width": run.size[0], "height": run.size[1],
        "clip_fps": run.fps, "first_frame": run.images[0].name, "last_frame": run.images[-1].name,
        "model": str(run.model), "model_data_licence": run.model_licence, "model_fallback": run.fallback,
        "frames_licence": M2CAI16_FRAMES_LICENCE,
        "settings": {"hold_s": 0.0, "hfov_deg": HFOV_DEG},
        "frames_with_tips": run.frames_with_tips, "bad_frames": run.bad_frames,
        "labels": None if run.labels is None else str(run.labels), "labelled_frames": run.labelled,
        "pipeline": None if run.metrics is None else run.metrics.as_dict(),
        "stills": [{"file": name, "frame": i, "image": run.images[i].name} for name, i in run.stills],
        "webm": run.webm,
    }


def _e(value: object) -> str:
    return html.escape(str(value))


def _fmt(x: float) -> str:
    return "–" if math.isnan(x) else f"{x:.3f}"


def _video_html(run: DemoRun) -> str:
    webm = '<source src="annotated.webm" type="video/webm">' if run.webm else ""
    return (f'<video controls loop muted autoplay style="max-width:100%">{webm}'
            '<source src="annotated.mp4" type="video/mp4"></video>\n'
            '<p><small>Boxes: the detector\'s tip regions (class, confidence); cyan dots: Algorithm B tip '
            'barycenters (orange: fallback to the box centre); red &times;: the tracking point; circles: r and R; '
            'arrow: the commanded lateral direction, its length the speed. Also as <a href="annotated.mp4">MP4</a> '
            '(mp4v: not every browser plays it); the input clip is <a href="frames.mp4">frames.mp4</a>.</small></p>')


def _model_html(run: DemoRun) -> str:
    text = f"<p>Detector: <code>{_e(run.model.name)}</code>"
    if run.fallback is not None:
        text += f' &mdash; <b style="color:#b00">{_e(run.fallback)}</b>'
    terms = (f"Its weights carry the licence of their training data: {_e(run.model_licence)}."
             if run.model_licence else "Its metadata names no data licence.")
    return text + f". {terms}</p>"


def _figures_html(run: DemoRun) -> str:
    if run.metrics is None:
        return "<p>No labels given (<code>--labels</code>): no figures.</p>"
    rows = "\n".join(
        f'<tr><th style="text-align:left">{_e(f["label"])}</th><td id="{f["key"]}" data-value="{f["value"]!r}">'
        f'{_fmt(f["value"])}</td><td>{_e(f["count"])}</td></tr>' for f in _figures(run.metrics))
    return (f"<h2>Pipeline figures ({run.labelled} of {len(run.images)} frames labelled)</h2>\n"
            "<p>Counted from <code>tips.csv</code> as <code>scopepilot detect-eval</code> counts them "
            "(<code>scopepilot.vision.tip_metrics</code>): the tips are its rows, the fused point its "
            f"<code>track_u_px, track_v_px</code>, the instrument boxes those of <code>{_e(run.labels)}</code> "
            "(SpecimenBag is no instrument). The detector saw the clip's frames, re-encoded in the MP4, where "
            "detect-eval reads the JPEGs: the two may differ a little.</p>\n"
            f'<table id="figures" cellpadding="4">\n{rows}\n</table>')


def _stills_html(run: DemoRun) -> str:
    cells = "\n".join(
        f'<figure style="display:inline-block;margin:4px"><img src="{_e(name)}" style="max-width:420px">'
        f"<figcaption><small>{_e(name)}: frame {i}, {_e(run.images[i].name)} "
        f"({_frame_number(run.images[i]) / RECORDING_FPS:.0f} s into the recording)</small></figcaption></figure>"
        for name, i in run.stills)
    truth = (" The mosaic draws the labelled instrument boxes in yellow over them: a tip outside every "
             "yellow box is a false tip, a yellow box without a tip a missed instrument."
             if run.labels is not None else "")
    return (f"<h2>Stills</h2>\n{cells}\n<p>All stills in one picture: <a href=\"{MOSAIC}\">{MOSAIC}</a>.{truth}</p>")


def _licence_html() -> str:
    return ("<h2>Licence</h2>\n<p id=\"licence\">The frames are from m2cai16-tool-locations, licensed "
            f"{_e(M2CAI16_FRAMES_LICENCE)}. The clip, the annotated video and the stills of this page are made "
            "from them and carry the same terms (CC BY-NC-SA 4.0: non-commercial research, credit both works, "
            "share alike). scopepilot's code is MIT-licensed; a detector trained on these frames carries the "
            "data's terms too (<code>--model rendered</code> is free of them).</p>")


def page_html(run: DemoRun) -> str:
    """The page: what ran, the annotated video, the figures, the stills, and the frames' licence."""
    w, h = run.size
    gaps = np.diff([_frame_number(p) / RECORDING_FPS for p in run.images])
    gap = f", {np.median(gaps):.0f} s apart in the recording" if len(gaps) else ""
    return f"""<!doctype html>
<html lang="en"><head><meta charset="utf-8"><title>scopepilot on real frames: {_e(run.video)}</title></head>
<body style="font-family:sans-serif;max-width:960px;margin:auto">
<h1>scopepilot on real laparoscopic frames: m2cai16-tool {_e(run.video)}</h1>
<p>{len(run.images)} frames ({_e(run.images[0].name)} &hellip; {_e(run.images[-1].name)}, {w}&times;{h} px{gap})
played at {run.fps:g} frames/s, through what <code>scopepilot track --hold 0</code> runs: detector, Algorithm B,
Eq. 14 tracking point and the space-vector command in open loop. Tips are not held between frames: the frames are
seconds apart. {run.frames_with_tips} frames with tips{f", {run.bad_frames} unreadable" if run.bad_frames else ""}.</p>
{_model_html(run)}
{_video_html(run)}
{_figures_html(run)}
{_stills_html(run)}
{_licence_html()}
<p><small>Files: <a href="tips.csv">tips.csv</a> (track's CSV), <a href="frames.csv">frames.csv</a> (each frame's
image), <a href="metrics.json">metrics.json</a>.</small></p>
</body></html>
"""
