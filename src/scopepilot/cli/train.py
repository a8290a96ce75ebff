"""``scopepilot train`` (offline YOLO training) and ``scopepilot make-tip-data``."""

from __future__ import annotations

from pathlib import Path
from typing import Optional

import typer
from rich.console import Console
from rich.markup import escape
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn, TimeRemainingColumn

from scopepilot.cli.app import app
from scopepilot.cli.errors import fail

console = Console(stderr=True)


def parse_imgsz(text: str, option: str = "--imgsz") -> int | tuple[int, int]:
    """``N`` or ``(H, W)`` (px) from ``"N"``, ``"H,W"`` or ``"HxW"``; :func:`fail` naming ``option`` otherwise."""
    parts = [p for p in text.replace("x", ",").split(",") if p]
    try:
        vals = [int(p) for p in parts]
    except ValueError:
        fail(f"{option}: image size must be N or H,W in pixels, got '{text}'")
    if len(vals) not in (1, 2) or any(v <= 0 or v % 32 for v in vals):
        fail(f"{option}: image size must be N or H,W, multiples of 32 (the largest stride), got '{text}'")
    return vals[0] if len(vals) == 1 else (vals[0], vals[1])


def check_out(path: Path, check, option: str = "--out", inputs=()) -> Path:
    """``check(path, option, inputs)`` from :mod:`scopepilot.outputs`, its refusal as one ``error:`` line."""
    from scopepilot.outputs import OutputError

    try:
        return check(path, option, inputs=list(inputs))
    except OutputError as exc:
        fail(str(exc))


@app.command(
    "train",
    help=(
        "Train a tip detector with Ultralytics, offline: the network is built from a model yaml "
        "(random initialization, nothing is downloaded), then exported to ONNX for `scopepilot track`. "
        "Shipped configs: scopepilot-nano (fast default), scopepilot-lite0 (an EfficientNet-Lite0 backbone "
        "with ImageNet weights from the installed train extra, for small real data sets), "
        "yolov3-darknet53-tableii (seed 001 Table II, "
        "640x480), yolov5s-appendix-d2 (seed 000 Appendix D.2, 608x608). A .pt file as --model "
        "continues training from its weights (AdamW at a low learning rate, no warm-up). "
        "Needs the 'train' extra."
    ),
)
def train(
    data: Path = typer.Option(..., "--data", help="Ultralytics data.yaml (see `scopepilot make-tip-data`)."),
    model: str = typer.Option("scopepilot-nano", "--model", help="Model yaml path, shipped config name, .pt weights to continue from, or a float ONNX export of scopepilot-nano (its weights are recovered, e.g. the render-trained scopepilot-nano-384x512-float.onnx)."),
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
    real_optics: bool = typer.Option(False, "--real-optics", help="Augment every training image with real laparoscopic optics: specular glints, smoke, blood, blur, colour and exposure shifts, the scope's circular border."),
    lr0: Optional[float] = typer.Option(None, "--lr0", min=1e-6, max=1.0, help="Initial learning rate; default 4e-4 (AdamW) for a .pt or .onnx model, Ultralytics' choice for a yaml."),
    nominal_batch: int = typer.Option(64, "--nominal-batch", min=1, help="Ultralytics' nbs: gradients of nominal-batch/batch batches are summed per optimizer step; --nominal-batch equal to --batch gives one step per batch (4x the updates of the default at batch 16)."),
    resume: bool = typer.Option(False, "--resume", help="Continue the interrupted run in --out from its weights/last.pt (saved every epoch), with the settings it was started with: a long CPU run trains in chunks that survive being cut off."),
) -> None:
    from scopepilot.vision.ultralytics_detector import resolve_model_config
    from scopepilot.vision.ultralytics_detector import train as train_model

    if not data.is_file():
        fail(f"--data: data file '{data}' not found")
    if not resume and model.endswith(".onnx"):
        model = str(_weights_from_onnx(Path(model), out, data, imgsz))
    if resume:
        cfg = out / "weights" / "last.pt"
        if not cfg.is_file():
            fail(f"--resume: nothing to resume in {out} (no weights/last.pt); start the run without --resume")
    else:
        try:
            cfg = resolve_model_config(model)
        except FileNotFoundError as exc:
            fail(f"--model: {exc}")
    exp = parse_imgsz(export_imgsz, "--export-imgsz") if export_imgsz else None
    if not resume:
        _check_run_folder(out, data, cfg)
    columns = [TextColumn("[bold]train"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn(), TimeRemainingColumn()]
    with Progress(*columns, console=console) as progress:
        task = progress.add_task("epochs", total=epochs)
        try:
            result = train_model(data, model, epochs, imgsz, out, batch=batch, workers=workers, seed=seed,
                                 export_imgsz=exp, threads=threads, flipud=flipud, save_epochs=save_epochs,
                                 real_optics=real_optics, resume=resume, lr0=lr0, nominal_batch=nominal_batch,
                                 # the run's own epoch count: a resumed run keeps the one it started with
                                 on_epoch=lambda e, n: progress.update(task, completed=min(e, n), total=n))
        except (ImportError, RuntimeError) as exc:  # the training extra is not installed
            fail(str(exc))
    m = result.metrics
    console.print(escape(f"weights {result.weights}\nonnx    {result.onnx}"), soft_wrap=True)
    console.print(f"val: precision {m['precision']:.3f}  recall {m['recall']:.3f}  mAP50 {m['mAP50']:.3f}  mAP50-95 {m['mAP50-95']:.3f}")


#: training images that calibrate the BatchNorm statistics of weights recovered from ONNX
CALIBRATION_IMAGES = 64


def _weights_from_onnx(onnx_file: Path, out: Path, data: Path, imgsz: int) -> Path:
    """A float ONNX detector as a checkpoint to fine-tune from (``OUT.start.pt`` beside the run folder),
    its BatchNorms calibrated on training images so that fine-tuning starts from the exported network."""
    from scopepilot.vision.checkpoint_from_onnx import calibrate_batchnorm, checkpoint_from_onnx
    from scopepilot.vision.evaluation import split_images
    from scopepilot.vision.ultralytics_detector import resolve_model_config

    if not onnx_file.is_file():
        fail(f"--model: ONNX file '{onnx_file}' not found")
    start = out.parent / f"{out.name}.start.pt"  # outside the run folder, which Ultralytics rewrites
    try:
        checkpoint_from_onnx(onnx_file, resolve_model_config("scopepilot-nano"), start)
        images = split_images(data, "train")
        step = max(1, len(images) // CALIBRATION_IMAGES)
        calibrate_batchnorm(start, images[::step][:CALIBRATION_IMAGES], imgsz)
    except (ValueError, FileNotFoundError) as exc:
        fail(f"--model: {exc}")
    return start


def _check_run_folder(out: Path, data: Path, model_file: Path) -> None:
    """Refuse a run folder that is unusable, or holds the weights to continue from.

    Ultralytics writes ``weights/best.pt``, ``last.pt`` and ``args.yaml`` into the run folder
    over whatever is there, so ``--model runs/a/weights/best.pt --out runs/a`` would overwrite
    the very weights the run starts from.
    """
    from scopepilot.outputs import check_output_dir

    check_out(out, check_output_dir, inputs=[data, model_file])
    if out.resolve() in model_file.resolve().parents:
        fail(f"--out: {out} holds the --model file {model_file}, which training would overwrite; "
             "choose another run folder")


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
    from scopepilot.outputs import check_output_dir
    from scopepilot.vision.synthetic import write_yolo_dataset

    check_out(out, check_output_dir)
    with console.status(f"rendering {n_train + n_val} images"):
        yaml_path = write_yolo_dataset(out, n_train, n_val, seed=seed)
    console.print(escape(f"data set → {yaml_path}"), soft_wrap=True)
