"""From trained weights to shipped files: ``scopepilot export`` (ONNX), ``average`` (model soups), ``quantize`` (int8)."""

from __future__ import annotations

import contextlib
from pathlib import Path
from typing import Iterator, Optional

import typer
from rich.console import Console
from rich.markup import escape

from scopepilot.cli.app import app
from scopepilot.cli.errors import fail
from scopepilot.cli.track import check_score_option
from scopepilot.cli.train import check_out, parse_imgsz
from scopepilot.vision.licence import M2CAI16_DATA_LICENCE

console = Console(stderr=True)


def _report(onnx_path: Path, kind: str = "") -> None:
    """Read the written file back, as `track` and `simulate --vision` will load it, and say what it is."""
    from scopepilot.vision.licence import detector_data_licence
    from scopepilot.vision.model_settings import detector_nms_iou, detector_score
    from scopepilot.vision.onnx_detector import OnnxDetector

    det = OnnxDetector(onnx_path)
    h, w = det.input_hw
    licence = detector_data_licence(det)
    terms = f", data licence: {licence}" if licence else ""
    carried = detector_nms_iou(det)
    terms += f", NMS IoU {carried:g}" if carried is not None else ""
    score = detector_score(det)
    terms += f", box score {score}" if score is not None else ""
    # soft_wrap: one line whatever the terminal width (a long path must not split the size)
    console.print(escape(f"onnx    {onnx_path} ({kind}input {h}x{w}, classes {', '.join(det.class_names)}{terms})"),
                  soft_wrap=True)


def _data_licence(text: str | None) -> str | None:
    """``--data-licence`` as it will be stored (one line), ``None`` when not given; a bad one is one error line."""
    from scopepilot.vision.licence import check_licence_text

    if text is None:
        return None
    try:
        return check_licence_text(text)
    except ValueError as exc:
        fail(f"--data-licence: {exc}")


def _check_out(out: Path, inputs: list[Path]) -> None:
    """Refuse, before the work, an ``--out`` that is an input, a folder, read-only or under a file."""
    from scopepilot.outputs import check_output_file

    check_out(out, check_output_file, inputs=inputs)


@contextlib.contextmanager
def _written_whole(out: Path) -> Iterator[Path]:
    """A temporary path beside ``out``, renamed onto it when the block succeeds.

    A failure, Ctrl-C or kill half-way leaves an existing ``out`` as it was, never a
    truncated model file that `track` would refuse to load.
    """
    from scopepilot.outputs import atomic_path, sigterm_as_interrupt

    out.parent.mkdir(parents=True, exist_ok=True)
    # kill (SIGTERM) unwinds like Ctrl-C, so that the temporary file is removed too
    with sigterm_as_interrupt(), atomic_path(out) as tmp:
        yield tmp


@app.command(
    "export",
    help=(
        "Export trained weights (.pt, e.g. a run's weights/best.pt) to ONNX at one input size: "
        "opset 17, static shape, no NMS in the graph, weights stored as float16 (float32 arithmetic). "
        "The shipped detector's three files are one set of weights exported at 384,512, then quantized "
        "(`scopepilot quantize`) for the default, kept in float as the reference, and exported at "
        "320,416 and quantized for the fast file. Weights trained on data under their own licence "
        "carry it: --data-licence TEXT stores it in the file's metadata (key data_licence; `quantize` "
        "keeps it), and loading such a model prints a one-line notice naming the terms. For weights "
        "trained on m2cai16-tool-locations: --data-licence \"" + M2CAI16_DATA_LICENCE + "\". "
        "Needs the 'train' extra."
    ),
)
def export(
    weights: Path = typer.Argument(..., help="Ultralytics .pt weights."),
    imgsz: str = typer.Option(..., "--imgsz", help="ONNX input size N or H,W in pixels (multiples of 32), e.g. 320,416 for 4:3 frames."),
    out: Path = typer.Option(..., "--out", help="ONNX file to write."),
    data_licence: Optional[str] = typer.Option(
        None, "--data-licence", metavar="TEXT",
        help="The licence of the training data, which the weights carry apart from scopepilot's MIT licence "
             "(one line, e.g. 'CC BY-NC-SA 4.0 (m2cai16-tool)'); written into the ONNX metadata as data_licence."),
    algorithm_b: Optional[str] = typer.Option(
        None, "--algorithm-b", metavar="seed|rendered|real|FILE.yaml",
        help="The Algorithm B setting the file carries for its boxes (metadata scopepilot_algorithm_b), used by "
             "track, stats and detect-eval unless a --config gives perception.algorithm_b: 'real' for weights "
             "trained on real frames (glint rejection), 'rendered' for the rendered view, 'seed' for seed 000's, "
             "or a YAML file's perception.algorithm_b section (a track --config, or fit-algorithm-b's output)."),
    nms_iou: Optional[float] = typer.Option(
        None, "--nms-iou", min=0.01, max=1.0,
        help="The NMS IoU threshold the file carries (metadata scopepilot_nms_iou), used by track, stats, run and "
             "detect-eval unless track's or detect-eval's --iou is given; without it they use 0.7. 0.5 for the "
             "real-trained model."),
    score: Optional[str] = typer.Option(
        None, "--score", metavar="max|any",
        help="How the file's boxes are scored (metadata scopepilot_score): 'max', the best class's score "
             "(Ultralytics'; what a file without the entry gets), or 'any', 1 - prod(1 - p_c), the chance that the "
             "box holds some instrument, which keeps a jaw whose class the detector cannot decide. 'any' for the "
             "real-trained model."),
) -> None:
    from scopepilot.vision.ultralytics_detector import export_onnx

    if not weights.is_file() or weights.suffix != ".pt":
        fail(f"WEIGHTS: '{weights}' is not a .pt weights file")
    size = parse_imgsz(imgsz)
    licence = _data_licence(data_licence)
    setting = _algorithm_b(algorithm_b)
    check_score_option(score)
    _check_out(out, [weights])
    try:
        with _written_whole(out) as tmp:
            export_onnx(weights, size, tmp)
            if licence is not None:  # inside the block: a file without its terms never reaches --out
                _write_licence(tmp, licence)
            if setting is not None:
                from scopepilot.vision.model_settings import write_algorithm_b

                write_algorithm_b(tmp, setting)
            if nms_iou is not None:
                from scopepilot.vision.model_settings import write_nms_iou

                write_nms_iou(tmp, nms_iou)
            if score is not None:
                from scopepilot.vision.model_settings import write_score

                write_score(tmp, score)
    except (ImportError, RuntimeError) as exc:  # torch / ultralytics missing
        fail(f"{exc}; install the training extra: pip install 'scopepilot[train]'")
    _report(out)


def _algorithm_b(name: str | None):
    """``--algorithm-b`` as a setting, ``None`` when not given; an unknown name or a bad file is one error line."""
    from scopepilot.vision.model_settings import PRESETS

    if name is None:
        return None
    if name in PRESETS:
        return PRESETS[name]()
    if Path(name).suffix.lower() in (".yaml", ".yml"):
        return _algorithm_b_file(Path(name))
    fail(f"--algorithm-b: must be one of {', '.join(PRESETS)} or a .yaml file, got {name!r}")


def _algorithm_b_file(path: Path):
    """The ``perception.algorithm_b`` section of a YAML file, validated; any flaw is one line naming the file."""
    from pydantic import ValidationError

    from scopepilot.cli.errors import validation_message
    from scopepilot.cli.track import read_yaml_mapping
    from scopepilot.vision import AlgorithmBConfig

    where = f"--algorithm-b {path}"
    if not path.is_file():
        fail(f"{where}: no such file")
    section = (read_yaml_mapping(path, where).get("perception") or {})
    if not isinstance(section, dict) or section.get("algorithm_b") is None:
        fail(f"{where}: no perception.algorithm_b section (write it as track's --config has it)")
    try:
        return AlgorithmBConfig.model_validate(section["algorithm_b"])
    except ValidationError as err:
        fail(f"{where}: " + validation_message(err, prefix="perception.algorithm_b."))


def _write_licence(path: Path, licence: str) -> None:
    """Store ``licence`` in the ONNX file's metadata; a missing ``onnx`` package is an ImportError."""
    from scopepilot.vision.licence import write_data_licence

    write_data_licence(path, licence)


@app.command(
    "average",
    help=(
        "Average the weights of several checkpoints of one network into one .pt (a uniform "
        "'model soup'): epochs of a fine-tuning run, or runs fine-tuned from the same weights. "
        "The result is often better than each of them; score it (`scopepilot export`, then "
        "`scopepilot detect-eval`) before using it. Networks trained from different random "
        "initializations do not average. Needs the 'train' extra."
    ),
)
def average(
    weights: list[Path] = typer.Argument(..., help="Two or more Ultralytics .pt files of the same architecture and classes."),
    out: Path = typer.Option(..., "--out", help="The averaged .pt to write."),
) -> None:
    from scopepilot.vision.ultralytics_detector import average_checkpoints

    _check_out(out, weights)
    try:
        with _written_whole(out) as tmp:
            average_checkpoints(weights, tmp)
    except (ImportError, RuntimeError) as exc:  # torch / ultralytics missing
        fail(f"{exc}; install the training extra: pip install 'scopepilot[train]'")
    except (FileNotFoundError, ValueError) as exc:
        fail(f"WEIGHTS: {exc}")
    console.print(escape(f"weights {out} (the mean of {len(weights)} checkpoints)"), soft_wrap=True)


@app.command(
    "quantize",
    help=(
        "Quantize an ONNX detector export to int8 (ONNX Runtime static quantization, QDQ): the "
        "convolutions in int8 with ranges calibrated on training frames, the head's box and score "
        "decoding in float. On a CPU with VNNI or AMX int8 instructions it runs 1.3-1.8x faster "
        "than float at nearly the same mAP; the shipped default is the 384x512 export quantized "
        "this way (on an x86 CPU without VNNI int8 may lose accuracy: keep the float file there). "
        "Score the result with `scopepilot detect-eval`. Needs the 'onnx' package (the "
        "'train' extra); the quantized file runs on plain onnxruntime."
    ),
)
def quantize(
    model: Path = typer.Argument(..., help="Float ONNX export (`scopepilot export`)."),
    calibration: Path = typer.Option(..., "--calibration", help="Ultralytics data.yaml (its train folders) or a folder of images to calibrate on."),
    out: Path = typer.Option(..., "--out", help="The int8 ONNX file to write."),
    frames: int = typer.Option(128, "--frames", min=1, help="Calibration frames, drawn at random from the data file's training split or the folder."),
    seed: int = typer.Option(0, "--seed", help="Which calibration frames are drawn."),
) -> None:
    from scopepilot.vision.onnx_detector import ModelLoadError
    from scopepilot.vision.quantize import quantize_int8

    _check_out(out, [model, calibration])
    try:
        with _written_whole(out) as tmp, console.status("calibrating and quantizing"):
            quantize_int8(model, calibration, tmp, frames=frames, seed=seed)
    except ImportError as exc:
        fail(f"{exc}; install the 'onnx' package: pip install 'scopepilot[train]'")
    except ModelLoadError as exc:
        fail(f"MODEL: {exc}")
    except (FileNotFoundError, ValueError) as exc:
        fail(f"--calibration: {exc}")
    _report(out, "int8, ")
