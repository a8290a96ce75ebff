"""``scopepilot detect-eval``: precision, recall and mAP50 of a detector on a labelled data set."""

from __future__ import annotations

from pathlib import Path
from typing import Optional

import typer
from rich.console import Console
from rich.markup import escape
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn
from rich.table import Table

from scopepilot.cli.app import app
from scopepilot.cli.errors import fail, warn
from scopepilot.cli.track import read_yaml_mapping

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
        fail(f"--data: data file '{data}' not found")
    read_yaml_mapping(data, f"--data {data}")  # a binary or malformed file: one line, not a traceback
    if not model.is_file():
        fail(f"--model: model file '{model}' not found")
    if model.suffix == ".pt":
        m = _validate_pt(data, model, imgsz, conf, iou)
        per_class, names = {}, []
    else:
        try:
            det = OnnxDetector(model, conf=conf, iou=iou, agnostic=agnostic, multi_label=not (agnostic or single_label))
        except ModelLoadError as exc:
            fail(f"--model: {exc}")
        other = class_names_match(det, data)
        if other is not None:
            warn(f"data classes {list(other)} differ from the model's {list(det.class_names)}")
        cols = [TextColumn("[bold]detect-eval"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn()]
        try:
            with Progress(*cols, console=Console(stderr=True)) as progress:
                task = progress.add_task("images", total=None)
                res = evaluate_detector(det, data, split, on_image=lambda i, n: progress.update(task, completed=i, total=n))
        except ValueError as exc:
            fail(str(exc))
        m = res.as_dict()
        per_class, names = res.class_map50, list(det.class_names)
    table = Table(title=escape(f"{model.name} on {data} ({split})"))  # a title is markup
    for k in ("precision", "recall", "mAP50", "mAP50-95"):
        table.add_column(k, justify="right")
    table.add_row(*(f"{m[k]:.3f}" for k in ("precision", "recall", "mAP50", "mAP50-95")))
    console.print(table)
    if per_class:  # where the mean hides a weak class
        console.print(escape("mAP50 by class: " + ", ".join(
            f"{names[c] if c < len(names) else c} {ap:.3f}" for c, ap in sorted(per_class.items()))), soft_wrap=True)


def _validate_pt(data: Path, model: Path, imgsz: int, conf: float, iou: float) -> dict[str, float]:
    """Ultralytics' validator on a .pt model; a missing training extra is one error line."""
    from scopepilot.vision.ultralytics_detector import validate

    try:
        return validate(data, model, imgsz=imgsz, conf=conf, iou=iou)
    except (ImportError, RuntimeError) as exc:
        fail(str(exc))
