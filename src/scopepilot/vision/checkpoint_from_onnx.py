"""Trainable Ultralytics weights recovered from a shipped ONNX detector, to fine-tune from.

The repository ships detectors as ONNX files only (the ``.pt`` checkpoints they were
exported from stayed in the training runs). Ultralytics' export fuses each convolution
with its BatchNorm (``W' = γ/σ·W``, ``b' = β − γ·μ/σ``), and keeps the parameter names
(``model.4.m.1.cv2.conv.weight``), so the fused network is recovered exactly by giving
every ``Conv`` block the exported weight and an *identity* BatchNorm: ``γ = 1``, ``β = b'``,
running mean 0 and running variance ``1 − ε`` (so that ``σ = √(var + ε) = 1``). In
evaluation mode the recovered network computes what the ONNX file computes (a test checks
the raw outputs); in training the BatchNorm layers start from identity and learn again.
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
