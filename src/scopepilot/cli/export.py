"""From trained weights to shipped files: ``scopepilot export`` (ONNX), ``average`` (model soups), ``quantize`` (int8)."""

from __future__ import annotations

from pathlib import Path

import typer
from rich.console import Console

from scopepilot.cli.app import app
from scopepilot.cli.train import parse_imgsz

console = Console(stderr=True)


def _report(onnx_path: Path, kind: str = "") -> None:
    """Read the written file back, as `track` and `simulate --vision` will load it, and say what it is."""
    from scopepilot.vision.onnx_detector import OnnxDetector

    det = OnnxDetector(onnx_path)
    h, w = det.input_hw
    console.print(f"onnx    {onnx_path} ({kind}input {h}x{w}, classes {', '.join(det.class_names)})")


@app.command(
    "export",
    help=(
        "Export trained weights (.pt, e.g. a run's weights/best.pt) to ONNX at one input size: "
        "opset 17, static shape, no NMS in the graph, weights stored as float16 (float32 arithmetic). "
        "The shipped detector's three files are one set of weights exported at 384,512, then quantized "
        "(`scopepilot quantize`) for the default, kept in float as the reference, and exported at "
        "320,416 and quantized for the fast file. Needs the 'train' extra."
    ),
)
def export(
    weights: Path = typer.Argument(..., help="Ultralytics .pt weights."),
    imgsz: str = typer.Option(..., "--imgsz", help="ONNX input size N or H,W in pixels (multiples of 32), e.g. 320,416 for 4:3 frames."),
    out: Path = typer.Option(..., "--out", help="ONNX file to write."),
) -> None:
    from scopepilot.vision.ultralytics_detector import export_onnx

    if not weights.is_file() or weights.suffix != ".pt":
        raise typer.BadParameter(f"'{weights}' is not a .pt weights file", param_hint="WEIGHTS")
    size = parse_imgsz(imgsz)
    out.parent.mkdir(parents=True, exist_ok=True)
    export_onnx(weights, size, out)
    _report(out)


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

    try:
        average_checkpoints(weights, out)
    except (ImportError, RuntimeError) as exc:  # torch / ultralytics missing
        raise typer.BadParameter(f"{exc}; install the training extra: pip install 'scopepilot[train]'") from exc
    except (FileNotFoundError, ValueError) as exc:
        raise typer.BadParameter(str(exc), param_hint="WEIGHTS") from exc
    console.print(f"weights {out} (the mean of {len(weights)} checkpoints)")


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

    out.parent.mkdir(parents=True, exist_ok=True)
    try:
        with console.status("calibrating and quantizing"):
            quantize_int8(model, calibration, out, frames=frames, seed=seed)
    except ImportError as exc:
        raise typer.BadParameter(f"{exc}; install the 'onnx' package: pip install 'scopepilot[train]'") from exc
    except ModelLoadError as exc:
        raise typer.BadParameter(str(exc), param_hint="MODEL") from exc
    except (FileNotFoundError, ValueError) as exc:
        raise typer.BadParameter(str(exc), param_hint="--calibration") from exc
    _report(out, "int8, ")
