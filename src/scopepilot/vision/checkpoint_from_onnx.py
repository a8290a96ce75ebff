"""Trainable Ultralytics weights recovered from a shipped ONNX detector, to fine-tune from.

The repository ships detectors as ONNX files only (the ``.pt`` checkpoints they were
exported from stayed in the training runs). Ultralytics' export fuses each convolution
with its BatchNorm (``W' = γ/σ·W``, ``b' = β − γ·μ/σ``), and keeps the parameter names
(``model.4.m.1.cv2.conv.weight``), so the fused network is recovered exactly by giving
every ``Conv`` block the exported weight and an *identity* BatchNorm: ``γ = 1``, ``β = b'``,
running mean 0 and running variance ``1 − ε`` (so that ``σ = √(var + ε) = 1``). In
evaluation mode the recovered network computes what the ONNX file computes (a test checks
the raw outputs).

In *training* mode a BatchNorm normalizes by the batch's own statistics, so an identity
BatchNorm would not keep the function: the fine-tuning would start from a different
network. :func:`calibrate_batchnorm` therefore measures, on training images, the mean ``μ``
and variance ``σ²`` of every convolution's output and sets ``running_mean = μ``,
``running_var = σ²``, ``γ = √(σ² + ε)``, ``β = b' + μ``: the evaluation output is unchanged
(exactly), and the training output matches it as far as a batch's statistics match the
calibration set's.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np


def onnx_weights(onnx_path: str | Path) -> tuple[dict[str, np.ndarray], dict[str, str]]:
    """The float32 initializers of an ONNX file by their original names, and its metadata."""
    import onnx  # noqa: PLC0415
    from onnx import numpy_helper  # noqa: PLC0415

    model = onnx.load(str(onnx_path))
    weights = {}
    for init in model.graph.initializer:
        name = init.name.removesuffix("_fp16")  # store_weights_fp16 keeps W as W_fp16 + Cast
        weights[name] = numpy_helper.to_array(init).astype(np.float32)
    if any(n.op_type == "QuantizeLinear" for n in model.graph.node):
        raise ValueError(f"{onnx_path} is quantized (int8); recover weights from its float file instead")
    return weights, {p.key: p.value for p in model.metadata_props}


def checkpoint_from_onnx(onnx_path: str | Path, model_yaml: str | Path, out_path: str | Path) -> Path:
    """Write an Ultralytics checkpoint (``.pt``) with the weights of a float ONNX export.

    Parameters
    ----------
    onnx_path : path
        A float ONNX file exported by Ultralytics (``scopepilot export``); not an int8 one.
    model_yaml : path
        The architecture it was exported from (e.g. ``vision/models/scopepilot-nano.yaml``).
    out_path : path
        The checkpoint to write: a finished one (no optimizer state) that
        ``scopepilot train --model`` fine-tunes from.

    Raises
    ------
    ValueError
        When a tensor of the architecture has no counterpart of the same shape in the file.
    """
    import ast  # noqa: PLC0415

    import torch  # noqa: PLC0415
    from ultralytics.nn.modules.conv import Conv  # noqa: PLC0415
    from ultralytics.nn.tasks import DetectionModel  # noqa: PLC0415

    weights, meta = onnx_weights(onnx_path)
    names = ast.literal_eval(meta.get("names", "{}")) or {0: "object"}
    net = DetectionModel(str(model_yaml), nc=len(names), verbose=False)
    net.names = names
    state = net.state_dict()
    new = {}
    for mod_name, mod in net.named_modules():
        if isinstance(mod, Conv) and isinstance(mod.bn, torch.nn.BatchNorm2d):
            w, b = weights.get(f"{mod_name}.conv.weight"), weights.get(f"{mod_name}.conv.bias")
            if w is None or b is None or tuple(w.shape) != tuple(mod.conv.weight.shape):
                raise ValueError(f"{onnx_path}: no fused weights for '{mod_name}' of {model_yaml}; "
                                 "is it the architecture this file was exported from?")
            new[f"{mod_name}.conv.weight"] = torch.from_numpy(w)
            new[f"{mod_name}.bn.weight"] = torch.ones_like(mod.bn.weight)
            new[f"{mod_name}.bn.bias"] = torch.from_numpy(b)
            new[f"{mod_name}.bn.running_mean"] = torch.zeros_like(mod.bn.running_mean)
            new[f"{mod_name}.bn.running_var"] = torch.full_like(mod.bn.running_var, 1.0 - mod.bn.eps)
    for key, value in state.items():
        if key in new or not value.is_floating_point():
            continue
        found = weights.get(key)
        if found is None or tuple(found.shape) != tuple(value.shape):
            raise ValueError(f"{onnx_path}: no tensor '{key}' of shape {tuple(value.shape)} for {model_yaml}")
        new[key] = torch.from_numpy(found)
    state.update(new)
    net.load_state_dict(state)
    net.args = {"imgsz": ast.literal_eval(meta.get("imgsz", "640")), "task": "detect"}
    ckpt = {"model": net.half(), "ema": None, "optimizer": None, "updates": None, "epoch": -1, "best_fitness": None,
            "train_args": {"task": "detect"}, "recovered_from": str(onnx_path)}
    out = Path(out_path)
    out.parent.mkdir(parents=True, exist_ok=True)
    torch.save(ckpt, out)
    return out


def _letterboxed(path: Path, size: int) -> np.ndarray:
    """An image as Ultralytics trains on it: longest side ``size``, padded grey to a square, RGB, 0–1, CHW."""
    import cv2  # noqa: PLC0415

    img = cv2.imread(str(path))
    if img is None:
        raise ValueError(f"{path}: not an image")
    h, w = img.shape[:2]
    k = size / max(h, w)
    img = cv2.resize(img, (max(1, round(w * k)), max(1, round(h * k))), interpolation=cv2.INTER_LINEAR)
    out = np.full((size, size, 3), 114, np.uint8)
    top, left = (size - img.shape[0]) // 2, (size - img.shape[1]) // 2
    out[top:top + img.shape[0], left:left + img.shape[1]] = img
    return out[:, :, ::-1].transpose(2, 0, 1).astype(np.float32) / 255.0


def calibrate_batchnorm(checkpoint: str | Path, images: list[Path], imgsz: int, batch: int = 16) -> dict[str, int]:
    """Give the identity BatchNorms of a recovered checkpoint the statistics of ``images`` (see the module docstring).

    Parameters
    ----------
    checkpoint : path
        A checkpoint written by :func:`checkpoint_from_onnx`; rewritten in place.
    images : list of paths
        Training images (a few dozen suffice).
    imgsz : int
        The training size (px), longest side.

    Returns
    -------
    dict
        ``{"layers": calibrated BatchNorm layers, "images": images used}``.
    """
    import torch  # noqa: PLC0415
    from ultralytics.nn.modules.conv import Conv  # noqa: PLC0415

    if not images:
        raise ValueError("calibrate_batchnorm: no calibration images")
    ckpt = torch.load(checkpoint, map_location="cpu", weights_only=False)
    net = ckpt["model"].float().eval()
    convs = [m for m in net.modules() if isinstance(m, Conv) and isinstance(m.bn, torch.nn.BatchNorm2d)]
    sums = {id(m): [0.0, 0.0, 0] for m in convs}

    def hook(module, inputs, output, key):
        x = output.detach().double()
        acc = sums[key]
        acc[0] = acc[0] + x.sum(dim=(0, 2, 3))
        acc[1] = acc[1] + (x * x).sum(dim=(0, 2, 3))
        acc[2] += x.shape[0] * x.shape[2] * x.shape[3]

    handles = [m.conv.register_forward_hook(lambda mod, i, o, key=id(m): hook(mod, i, o, key)) for m in convs]
    with torch.no_grad():  # identity BatchNorms: this pass is the fused network, so the statistics are its own
        for k in range(0, len(images), batch):
            net(torch.from_numpy(np.stack([_letterboxed(p, imgsz) for p in images[k:k + batch]])))
    for h in handles:
        h.remove()
    for m in convs:
        total, total_sq, n = sums[id(m)]
        mean = total / n
        var = (total_sq / n - mean * mean).clamp_min(1e-12)
        bn = m.bn
        bias = bn.bias.detach().double()  # b' of the fused export
        bn.running_mean.copy_(mean.float())
        bn.running_var.copy_(var.float())
        bn.weight.data.copy_(torch.sqrt(var + bn.eps).float())
        bn.bias.data.copy_((bias + mean).float())
    ckpt["model"] = net.half()
    ckpt["batchnorm_calibrated_on"] = len(images)
    torch.save(ckpt, checkpoint)
    return {"layers": len(convs), "images": len(images)}
