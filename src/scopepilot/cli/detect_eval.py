"""``scopepilot detect-eval``: precision, recall and mAP50 of a detector on a labelled data set."""

from __future__ import annotations

from pathlib import Path
from typing import Optional

import typer
from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn
from rich.table import Table

from scopepilot.cli.app import app

console = Console()


@app.command(
    "detect-eval",
    help=(
        "Score a tip detector on the validation split of an Ultralytics data.yaml and print precision, "
        "recall, mAP50 and mAP50-95. An .onnx model is scored through scopepilot's own ONNX Runtime "
        "path (letterbox, decoding, NMS: what `track` runs), decoded and scored as Ultralytics' validator "
        "does (every class above --conf a candidate, class-wise NMS, its AP definitions), so that its "
        "figures compare with the validator's and with published mAPs; --single-label and --agnostic "
        "score the one-class-per-box output the pipeline acts on. A .pt model goes through Ultralytics' "
        "validator (needs the 'train' extra)."
    ),
)
def detect_eval(
    data: Path = typer.Option(..., "--data", help="Ultralytics data.yaml."),
    model: Optional[Path] = typer.Option(None, "--model", help="Detector (.onnx or .pt); default: the shipped ONNX model."),
    split: str = typer.Option("val", "--split", help="Data split to score."),
    conf: float = typer.Option(0.001, "--conf", min=0.0, max=1.0, help="Confidence threshold (low for mAP)."),
    iou: float = typer.Option(0.7, "--iou", min=0.01, max=1.0, help="NMS IoU threshold."),
    imgsz: int = typer.Option(320, "--imgsz", min=32, help="Input size for .pt models (px)."),
    agnostic: bool = typer.Option(False, "--agnostic", help="Class-agnostic NMS (one box per tip, as `track` runs) instead of the class-wise NMS of Ultralytics' validator."),
    single_label: bool = typer.Option(False, "--single-label", help="One class per box, the best (what the pipeline acts on), instead of every class above --conf as Ultralytics' validator decodes; --agnostic implies it."),
) -> None:
    from scopepilot.vision import SHIPPED_MODEL, ModelLoadError, OnnxDetector
    from scopepilot.vision.evaluation import class_names_match, evaluate_detector

    model = model or SHIPPED_MODEL
    if not data.is_file():
        console.print(f"[red]error:[/red] data file '{data}' not found")
        raise typer.Exit(2)
    if not model.is_file():
        console.print(f"[red]error:[/red] model file '{model}' not found")
        raise typer.Exit(2)
    if model.suffix == ".pt":
        from scopepilot.vision.ultralytics_detector import validate

        m = validate(data, model, imgsz=imgsz, conf=conf, iou=iou)
        per_class, names = {}, []
    else:
        try:
            det = OnnxDetector(model, conf=conf, iou=iou, agnostic=agnostic, multi_label=not (agnostic or single_label))
        except ModelLoadError as exc:
            console.print(f"[red]error:[/red] {exc}")
            raise typer.Exit(2) from exc
        other = class_names_match(det, data)
        if other is not None:
            console.print(f"[yellow]warning:[/yellow] data classes {list(other)} differ from the model's {list(det.class_names)}")
        cols = [TextColumn("[bold]detect-eval"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn()]
        try:
            with Progress(*cols, console=Console(stderr=True)) as progress:
                task = progress.add_task("images", total=None)
                res = evaluate_detector(det, data, split, on_image=lambda i, n: progress.update(task, completed=i, total=n))
        except ValueError as exc:
            console.print(f"[red]error:[/red] {exc}")
            raise typer.Exit(2) from exc
        m = res.as_dict()
        per_class, names = res.class_map50, list(det.class_names)
    table = Table(title=f"{model.name} on {data} ({split})")
    for k in ("precision", "recall", "mAP50", "mAP50-95"):
        table.add_column(k, justify="right")
    table.add_row(*(f"{m[k]:.3f}" for k in ("precision", "recall", "mAP50", "mAP50-95")))
    console.print(table)
    if per_class:  # where the mean hides a weak class
        console.print("mAP50 by class: " + ", ".join(
            f"{names[c] if c < len(names) else c} {ap:.3f}" for c, ap in sorted(per_class.items())))
