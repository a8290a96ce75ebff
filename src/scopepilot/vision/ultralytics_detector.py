"""Ultralytics backend: offline training, validation, ONNX export, and a reference detector.

Ultralytics (and torch) are imported lazily, only here, so that inference with the
shipped ONNX model needs neither. Everything runs offline: models are built from a model
yaml (no pretrained weights), plots are off (they would fetch a font) and AMP is off
(its check would fetch ``yolo11n.pt``).
"""

from __future__ import annotations

import os
import shutil
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Sequence

import numpy as np

from scopepilot.vision.detection import Detection, validate_frame

MODELS_DIR = Path(__file__).with_name("models")


def _offline_env() -> None:
    """Keep Ultralytics off the network and its settings out of the user's home."""
    os.environ.setdefault("YOLO_OFFLINE", "1")
    os.environ.setdefault("YOLO_CONFIG_DIR", str(Path(tempfile.gettempdir()) / "scopepilot-ultralytics"))
    os.environ.setdefault("YOLO_VERBOSE", "False")


def _ultralytics() -> Any:
    _offline_env()
    try:
        import ultralytics  # noqa: PLC0415  (lazy: heavy, optional)
    except ImportError as exc:  # pragma: no cover - depends on the install
        raise RuntimeError(
            "ultralytics is not installed; install the training extra: pip install 'scopepilot[train]'"
        ) from exc
    _register_backbones()
    return ultralytics


def _register_backbones() -> None:
    """Make the pretrained backbone of ``scopepilot-lite0.yaml`` known, where the train extra installed it."""
    try:
        from scopepilot.vision import pretrained_backbone  # noqa: PLC0415
    except ImportError:  # pragma: no cover - torch missing: nothing can be built anyway
        return
    pretrained_backbone.register()


def resolve_model_config(model: str | Path) -> Path:
    """A model yaml path, or the name of one shipped in ``vision/models`` (with or without .yaml)."""
    p = Path(model)
    if p.is_file():
        return p
    for cand in (MODELS_DIR / p.name, MODELS_DIR / f"{p.name}.yaml"):
        if cand.is_file():
            return cand
    # network configs only: the folder also holds a detector's Algorithm B setting (a perception yaml)
    shipped = sorted(x.stem for x in MODELS_DIR.glob("*.yaml") if "backbone:" in x.read_text())
    raise FileNotFoundError(f"model config '{model}' not found; give a yaml path or one of {shipped}")


@dataclass(frozen=True)
class TrainResult:
    """Paths and metrics of a finished training run."""

    weights: Path
    onnx: Path
    metrics: dict[str, float]


#: optimizer and learning rate of a continued run (see :func:`train`): a quarter of the rate
#: Ultralytics' "auto" picks for 2 classes, decaying to 1 % of it
FINETUNE_OPTIMIZER = "AdamW"
FINETUNE_LR0 = 4e-4


def train(
    data: str | Path,
    model: str | Path,
    epochs: int,
    imgsz: int,
    out_dir: str | Path,
    batch: int = 16,
    workers: int = 2,
    seed: int = 0,
    export_imgsz: Sequence[int] | int | None = None,
    on_epoch: Callable[[int, int], None] | None = None,
    threads: int | None = None,
    flipud: float = 0.0,
    save_epochs: bool = False,
    real_optics: bool = False,
    resume: bool = False,
    lr0: float | None = None,
    nominal_batch: int = 64,
) -> TrainResult:
    """Train a detector from a model yaml (random init, offline) and export it to ONNX.

    Parameters
    ----------
    data : path
        Ultralytics ``data.yaml``.
    model : path or name
        Model yaml (see :func:`resolve_model_config`).
    epochs, imgsz, batch, workers, seed
        Training settings (imgsz in pixels, square).
    out_dir : path
        Run folder; receives ``weights/best.pt`` and ``best.onnx``.
    export_imgsz : int or (h, w), optional
        ONNX input size; defaults to ``imgsz``. A rectangle such as ``(256, 320)`` fits a
        4:3 frame with less padding.
    on_epoch : callable, optional
        ``on_epoch(epoch, epochs)`` after each epoch (progress bars).
    threads : int, optional
        PyTorch CPU threads; default every core (``os.cpu_count()``). Ultralytics would
        take one core fewer, which on a 2-core machine halves the threads: forward and
        backward of ``scopepilot-nano`` at batch 16, 416 px run 1.27× faster with 2 threads
        than with 1 here (the data loading stays in the main process on a CPU).
    flipud : float, optional
        Probability of an up-down flip per training image (Ultralytics' ``flipud``; its
        left-right flips stay at 0.5). An endoscope can be rolled to any angle, so the
        instruments may point any way in the image; with both flips every view is also seen
        rotated by 180°. (Ultralytics' ``degrees`` rotation would enlarge the boxes of thin
        oblique jaws, so it stays off.)
    save_epochs : bool, optional
        Also keep every epoch's weights, ``weights/epoch0.pt``, ``epoch1.pt``, … (Ultralytics
        counts from 0), e.g. to average the last few (:func:`average_checkpoints`).
    real_optics : bool, optional
        Add the augmentations of real laparoscopic optics (:mod:`scopepilot.vision.real_optics`:
        glints, smoke, blood, blur, colour, the circular border) to every training image.
    lr0 : float, optional
        Initial learning rate; default ``FINETUNE_LR0`` for a ``.pt`` model, Ultralytics' choice otherwise.
    nominal_batch : int, optional
        Ultralytics' ``nbs``: gradients are accumulated over ``nominal_batch / batch`` batches
        per optimizer step (64 / 16: 4). On a CPU, where batches are small and epochs few, a
        nominal batch equal to ``batch`` gives 4× as many updates for the same computation.
    resume : bool, optional
        Continue the interrupted run in ``out_dir`` from its ``weights/last.pt`` (saved after
        every epoch) with the settings it was started with; ``model``, ``epochs`` and the other
        training settings are then taken from the run, not from the arguments. A long CPU run
        is trained this way in chunks that survive being cut off.

    A ``.pt`` model continues training from its weights (*fine-tuning*), with
    ``FINETUNE_OPTIMIZER`` at ``FINETUNE_LR0`` and no warm-up. (Ultralytics loads the
    weights of a ``.pt`` model only with ``pretrained`` true; with ``pretrained=False``
    it silently trains the ``.pt`` file's architecture from random initialization.)
    """
    ul = _ultralytics()
    out = Path(out_dir).resolve()
    last = out / "weights" / "last.pt"
    if resume and not last.is_file():
        raise FileNotFoundError(f"nothing to resume in {out}: no weights/last.pt (start the run without --resume)")
    cfg = last if resume else resolve_model_config(model)
    finetune = cfg.suffix == ".pt"
    schedule = dict(optimizer=FINETUNE_OPTIMIZER, lr0=FINETUNE_LR0, warmup_epochs=0.0) if finetune else {}
    if lr0 is not None:
        schedule.update(optimizer=FINETUNE_OPTIMIZER if finetune else "AdamW", lr0=lr0)
    import ultralytics.utils.torch_utils as ul_torch  # noqa: PLC0415

    # select_device() sets torch's threads from this module constant (cores - 1) for CPU training
    ul_torch.NUM_THREADS = int(threads or os.cpu_count() or 1)
    yolo = ul.YOLO(str(cfg), task="detect")
    if on_epoch is not None:
        yolo.add_callback("on_fit_epoch_end", lambda tr: on_epoch(int(tr.epoch) + 1, int(tr.epochs)))
    if real_optics or (resume and _run_used_real_optics(out)):
        from scopepilot.vision import real_optics as optics  # noqa: PLC0415

        yolo.add_callback("on_pretrain_routine_end", lambda tr: optics.install(tr, seed=seed))
        (out / "real_optics.txt").parent.mkdir(parents=True, exist_ok=True)
        (out / "real_optics.txt").write_text(f"{optics.RealOpticsConfig()}\n")  # resume re-installs them
    if resume:
        yolo.train(resume=True)
    else:
        yolo.train(
            data=str(Path(data).resolve()), epochs=epochs, imgsz=imgsz, batch=batch, workers=workers,
            device="cpu", pretrained=finetune, amp=False, plots=False, seed=seed, deterministic=True,
            project=str(out.parent), name=out.name, exist_ok=True, verbose=False,
            close_mosaic=max(1, epochs // 4), cache="ram", flipud=flipud, save_period=1 if save_epochs else -1,
            nbs=nominal_batch,
            **schedule,
        )
    best = out / "weights" / "best.pt"
    onnx_path = export_onnx(best, export_imgsz or imgsz, out / "best.onnx")
    # score the exported file through the inference path `track` uses
    from scopepilot.vision.evaluation import evaluate_detector  # noqa: PLC0415
    from scopepilot.vision.onnx_detector import OnnxDetector  # noqa: PLC0415

    metrics = evaluate_detector(OnnxDetector(onnx_path, conf=0.001, iou=0.7), data).as_dict()
    return TrainResult(best, onnx_path, metrics)


def _run_used_real_optics(out: Path) -> bool:
    return (out / "real_optics.txt").is_file()


def average_checkpoints(weights: Sequence[str | Path], out_path: str | Path) -> Path:
    """Average the weights of several checkpoints of one network (a uniform *model soup*).

    Parameters
    ----------
    weights : sequence of paths
        Ultralytics ``.pt`` files of the same architecture and classes, typically epochs of
        one fine-tuning run or runs fine-tuned from the same weights. Of a checkpoint saved
        during training the EMA weights are taken (what its export would use).
    out_path : path
        The averaged checkpoint, a finished ``.pt`` (no optimizer state) that
        :func:`export_onnx`, ``scopepilot export`` and further training read.

    Every floating-point tensor, BatchNorm statistics included, becomes the mean of the
    inputs' (computed in float32, stored as float16 as Ultralytics stores weights); integer
    buffers are the first file's. Averaging works for weights that lie in one basin of the
    loss, which fine-tuning from common weights gives (Wortsman et al., "Model soups",
    ICML 2022); two networks trained from different random initializations average to
    nonsense, and nothing here can detect that, so score the result before using it.
    """
    import copy  # noqa: PLC0415

    import torch  # noqa: PLC0415

    _ultralytics()  # unpickling a checkpoint needs ultralytics' classes
    paths = [Path(w) for w in weights]
    if len(paths) < 2:
        raise ValueError(f"give at least two checkpoints to average, got {len(paths)}")
    nets, ckpts = [], []
    for p in paths:
        if not p.is_file():
            raise FileNotFoundError(f"checkpoint '{p}' not found")
        try:
            ckpt = torch.load(p, map_location="cpu", weights_only=False)
        except Exception as exc:  # noqa: BLE001  (torch raises several unrelated types for a bad file)
            raise ValueError(f"'{p}' could not be read as a checkpoint ({type(exc).__name__}: {str(exc)[:120]})") from exc
        net = (ckpt.get("ema") or ckpt.get("model")) if isinstance(ckpt, dict) else None
        if net is None or not hasattr(net, "state_dict"):
            raise ValueError(f"'{p}' is not an Ultralytics checkpoint (no 'ema' or 'model' network in it)")
        nets.append(net.float())
        ckpts.append(ckpt)
    states = [n.state_dict() for n in nets]
    ref = states[0]
    for p, net, sd in zip(paths[1:], nets[1:], states[1:]):
        if set(sd) != set(ref) or any(sd[k].shape != ref[k].shape for k in ref):
            raise ValueError(f"'{p}' is not the architecture of '{paths[0]}': only checkpoints of one network can be averaged")
        if dict(getattr(net, "names", {})) != dict(getattr(nets[0], "names", {})):
            raise ValueError(f"'{p}' has classes {net.names}, '{paths[0]}' has {nets[0].names}: they must be the same")
    mean = {k: (torch.stack([s[k] for s in states]).mean(0) if v.is_floating_point() else v) for k, v in ref.items()}
    soup = copy.deepcopy(nets[0])
    soup.load_state_dict(mean)
    out = dict(ckpts[-1])
    # a finished checkpoint: the network under "model", nothing to resume
    out.update(model=soup.half(), ema=None, optimizer=None, scaler=None, updates=None, epoch=-1,
               best_fitness=None, stopper=None, averaged_from=[str(p) for p in paths])
    Path(out_path).parent.mkdir(parents=True, exist_ok=True)
    torch.save(out, out_path)
    return Path(out_path)


def export_onnx(weights: str | Path, imgsz: Sequence[int] | int, out_path: str | Path, fp16_weights: bool = True) -> Path:
    """Export Ultralytics weights to an ONNX file (opset 17, static shape, no NMS).

    With ``fp16_weights`` the float32 weights are stored as float16 followed by a Cast to
    float32 (:func:`store_weights_fp16`): half the file size, and the same float32
    arithmetic at run time, since ONNX Runtime folds the casts when it loads the model.
    """
    import tempfile  # noqa: PLC0415

    ul = _ultralytics()
    size = list(imgsz) if not isinstance(imgsz, int) else imgsz
    out = Path(out_path)
    # Ultralytics writes its export next to the weights (x.pt -> x.onnx): export a copy in a
    # scratch folder, so that a file of that name beside the weights (an earlier export at
    # another size) is not overwritten
    with tempfile.TemporaryDirectory() as scratch:
        copy = Path(scratch) / Path(weights).name
        shutil.copyfile(weights, copy)
        yolo = ul.YOLO(str(copy), task="detect")
        produced = Path(yolo.export(format="onnx", imgsz=size, opset=17, simplify=False, dynamic=False, device="cpu"))
        shutil.copyfile(produced, out)
    if fp16_weights:
        store_weights_fp16(out)
    return out


def store_weights_fp16(path: str | Path, min_elements: int = 16) -> None:
    """Rewrite an ONNX file in place with its large float32 initializers stored as float16.

    Each such initializer ``W`` becomes ``W_fp16`` plus a node ``Cast(W_fp16) -> W``, so the
    graph, its inputs and outputs stay float32 (metadata such as class names is kept).
    """
    import onnx  # noqa: PLC0415  (export-time dependency only)
    from onnx import TensorProto, helper, numpy_helper  # noqa: PLC0415

    model = onnx.load(str(path))
    graph = model.graph
    keep, casts = [], []
    for init in graph.initializer:
        if init.data_type == TensorProto.FLOAT and int(np.prod(init.dims)) >= min_elements:
            arr = numpy_helper.to_array(init).astype(np.float16)
            half = numpy_helper.from_array(arr, name=init.name + "_fp16")
            keep.append(half)
            casts.append(helper.make_node("Cast", [half.name], [init.name], to=TensorProto.FLOAT,
                                          name=init.name + "_cast"))
        else:
            keep.append(init)
    del graph.initializer[:]
    graph.initializer.extend(keep)
    nodes = casts + list(graph.node)  # casts first keeps the node list topologically sorted
    del graph.node[:]
    graph.node.extend(nodes)
    onnx.checker.check_model(model)
    onnx.save(model, str(path))


def validate(data: str | Path, model: str | Path, imgsz: int = 320, conf: float = 0.001, iou: float = 0.7) -> dict[str, float]:
    """Precision, recall, mAP50 and mAP50-95 of ``model`` (.pt, or a square .onnx) by Ultralytics' validator."""
    ul = _ultralytics()
    model = Path(model)
    if not model.is_file():
        raise FileNotFoundError(f"model file '{model}' not found")
    yolo = ul.YOLO(str(model), task="detect")
    res = yolo.val(data=str(Path(data).resolve()), imgsz=imgsz, batch=1 if model.suffix == ".onnx" else 16,
                   conf=conf, iou=iou, device="cpu", plots=False, verbose=False, workers=0,
                   project=tempfile.mkdtemp(prefix="scopepilot-val-"))
    p, r, map50, map5095 = res.box.mean_results()
    return {"precision": float(p), "recall": float(r), "mAP50": float(map50), "mAP50-95": float(map5095)}


class UltralyticsDetector:
    """Reference detector through Ultralytics' own predictor (.pt or .onnx).

    Slower than :class:`~scopepilot.vision.onnx_detector.OnnxDetector`; used to validate
    it and for models that have not been exported.
    """

    def __init__(self, model: str | Path, imgsz: int | Sequence[int] = 320, conf: float = 0.25, iou: float = 0.7) -> None:
        ul = _ultralytics()
        if not Path(model).is_file():
            raise FileNotFoundError(f"model file '{model}' not found")
        self._yolo = ul.YOLO(str(model), task="detect")
        self.imgsz, self.conf, self.iou = imgsz, conf, iou
        names = self._yolo.names
        self._names = [names[i] for i in sorted(names)]

    @property
    def class_names(self) -> Sequence[str]:
        return self._names

    def detect(self, image_bgr: np.ndarray) -> list[Detection]:
        image_bgr = validate_frame(image_bgr)
        r = self._yolo.predict(image_bgr, imgsz=self.imgsz, conf=self.conf, iou=self.iou,
                               device="cpu", verbose=False)[0]
        xyxy = r.boxes.xyxy.cpu().numpy()
        confs = r.boxes.conf.cpu().numpy()
        cls = r.boxes.cls.cpu().numpy().astype(int)
        return [Detection.from_xyxy(*map(float, b), float(c), int(k), self._names[int(k)])
                for b, c, k in zip(xyxy, confs, cls)]
