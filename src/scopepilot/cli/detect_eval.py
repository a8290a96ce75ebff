"""``scopepilot detect-eval``: precision, recall and mAP50 of a detector on a labelled data set."""

from __future__ import annotations

from pathlib import Path

import typer
from rich.console import Console
from rich.table import Table

from scopepilot.cli.app import app

console = Console()


@app.command(
    "detect-eval",
    help=(
        "Evaluate a tip detector (.onnx or .pt) on the validation split of an Ultralytics data.yaml "
        "and print precision, recall, mAP50 and mAP50-95 (Ultralytics' validator). Needs the 'train' extra."
    ),
)
def detect_eval(
    data: Path = typer.Option(..., "--data", help="Ultralytics data.yaml."),
    model: Path = typer.Option(None, "--model", help="Detector file; default: the shipped ONNX model."),
    imgsz: int = typer.Option(0, "--imgsz", min=0, help="Input size (px); 0 = the ONNX model's own (largest side)."),
) -> None:
    from scopepilot.vision import SHIPPED_MODEL, ModelLoadError, OnnxDetector
    from scopepilot.vision.ultralytics_detector import validate

    model = model or SHIPPED_MODEL
    if not data.is_file():
        console.print(f"[red]error:[/red] data file '{data}' not found")
        raise typer.Exit(2)
    if not model.is_file():
        console.print(f"[red]error:[/red] model file '{model}' not found")
        raise typer.Exit(2)
    size = imgsz
    if model.suffix == ".onnx":
        try:
            size = size or max(OnnxDetector(model).input_hw)
        except ModelLoadError as exc:
            console.print(f"[red]error:[/red] {exc}")
            raise typer.Exit(2) from exc
    m = validate(data, model, imgsz=size or 320)
    table = Table(title=f"{model.name} on {data}")
    for k in ("precision", "recall", "mAP50", "mAP50-95"):
        table.add_column(k, justify="right")
    table.add_row(*(f"{m[k]:.3f}" for k in ("precision", "recall", "mAP50", "mAP50-95")))
    console.print(table)
