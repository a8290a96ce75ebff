"""``scopepilot train`` (offline YOLO training) and ``scopepilot make-tip-data``."""

from __future__ import annotations

from pathlib import Path
from typing import Optional

import typer
from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn, TimeRemainingColumn

from scopepilot.cli.app import app

console = Console(stderr=True)


def parse_imgsz(text: str) -> int | tuple[int, int]:
    parts = [p for p in text.replace("x", ",").split(",") if p]
    try:
        vals = [int(p) for p in parts]
    except ValueError as exc:
        raise typer.BadParameter(f"image size must be N or H,W in pixels, got '{text}'") from exc
    if len(vals) not in (1, 2) or any(v <= 0 or v % 32 for v in vals):
        raise typer.BadParameter(f"image size must be N or H,W, multiples of 32 (the largest stride), got '{text}'")
    return vals[0] if len(vals) == 1 else (vals[0], vals[1])


@app.command(
    "train",
    help=(
        "Train a tip detector with Ultralytics, offline: the network is built from a model yaml "
        "(random initialization, nothing is downloaded), then exported to ONNX for `scopepilot track`. "
        "Shipped configs: scopepilot-nano (fast default), yolov3-darknet53-tableii (seed 001 Table II, "
        "640x480), yolov5s-appendix-d2 (seed 000 Appendix D.2, 608x608). A .pt file as --model "
        "continues training from its weights (AdamW at a low learning rate, no warm-up). "
        "Needs the 'train' extra."
    ),
)
def train(
    data: Path = typer.Option(..., "--data", help="Ultralytics data.yaml (see `scopepilot make-tip-data`)."),
    model: str = typer.Option("scopepilot-nano", "--model", help="Model yaml path, shipped config name, or .pt weights to continue from."),
    epochs: int = typer.Option(10, "--epochs", min=1, help="Training epochs."),
    imgsz: int = typer.Option(320, "--imgsz", min=32, help="Square training size (px)."),
    export_imgsz: Optional[str] = typer.Option(None, "--export-imgsz", help="ONNX input size N or H,W (e.g. 256,320 for 4:3 frames); default --imgsz."),
    batch: int = typer.Option(16, "--batch", min=1),
    workers: int = typer.Option(1, "--workers", min=0, help="Data-loader processes."),
    out: Path = typer.Option(Path("runs/train"), "--out", help="Run folder: weights/best.pt and best.onnx."),
    seed: int = typer.Option(0, "--seed"),
    threads: Optional[int] = typer.Option(None, "--threads", min=1, help="PyTorch CPU threads; default: every core (Ultralytics alone takes one fewer)."),
    flipud: float = typer.Option(0.0, "--flipud", min=0.0, max=1.0, help="Probability of an up-down flip per training image (left-right flips stay at 0.5): a rolled scope shows instruments pointing any way."),
    save_epochs: bool = typer.Option(False, "--save-epochs", help="Also keep each epoch's weights as weights/epoch0.pt, epoch1.pt, ... (counted from 0), e.g. for `scopepilot average`."),
) -> None:
    from scopepilot.vision.ultralytics_detector import resolve_model_config
    from scopepilot.vision.ultralytics_detector import train as train_model

    if not data.is_file():
        raise typer.BadParameter(f"data file '{data}' not found", param_hint="--data")
    try:
        resolve_model_config(model)
    except FileNotFoundError as exc:
        raise typer.BadParameter(str(exc), param_hint="--model") from exc
    exp = parse_imgsz(export_imgsz) if export_imgsz else None
    columns = [TextColumn("[bold]train"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn(), TimeRemainingColumn()]
    with Progress(*columns, console=console) as progress:
        task = progress.add_task("epochs", total=epochs)
        result = train_model(data, model, epochs, imgsz, out, batch=batch, workers=workers, seed=seed,
                             export_imgsz=exp, threads=threads, flipud=flipud, save_epochs=save_epochs, on_epoch=lambda e, n: progress.update(task, completed=min(e, n)))
    m = result.metrics
    console.print(f"weights {result.weights}\nonnx    {result.onnx}")
    console.print(f"val: precision {m['precision']:.3f}  recall {m['recall']:.3f}  mAP50 {m['mAP50']:.3f}  mAP50-95 {m['mAP50-95']:.3f}")


@app.command(
    "make-tip-data",
    help=(
        "Generate a small labelled data set of synthetic instrument tips (grey shafts with jaws on a "
        "reddish tissue-like background; classes grasper and scissors) in Ultralytics layout, with its "
        "data.yaml. Deterministic by --seed."
    ),
)
def make_tip_data(
    out: Path = typer.Option(..., "--out", help="Output folder."),
    n_train: int = typer.Option(800, "--train", min=1, help="Training images."),
    n_val: int = typer.Option(150, "--val", min=1, help="Validation images."),
    seed: int = typer.Option(0, "--seed"),
) -> None:
    from scopepilot.vision.synthetic import write_yolo_dataset

    with console.status(f"rendering {n_train + n_val} images"):
        yaml_path = write_yolo_dataset(out, n_train, n_val, seed=seed)
    console.print(f"data set → {yaml_path}")
