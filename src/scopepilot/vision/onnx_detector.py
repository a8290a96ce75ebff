"""ONNX Runtime backend for Ultralytics YOLO exports (YOLOv5u / v8 / 11 detection heads).

The exported graph takes a letterboxed RGB image ``(1, 3, H, W)`` in [0, 1] and returns
``(1, 4 + C, N)``: per candidate the box ``(cx, cy, w, h)`` in letterboxed input pixels
and C class scores (already sigmoid). Decoding here: best class per candidate, its score
(the best class's, or the chance of any class, ``score``), confidence threshold, undo the letterbox, clip to the image, then class-wise
non-maximum suppression by OpenCV (``cv2.dnn.NMSBoxes``, class-agnostic by default, or
``cv2.dnn.NMSBoxesBatched``, class-wise), in the order Ultralytics uses.

The detector is picklable: the ONNX Runtime session is rebuilt in the receiving process,
so worker processes can each hold one.
"""

from __future__ import annotations

import ast
import functools
import platform
import warnings
from pathlib import Path
from typing import Any, Sequence

import cv2
import numpy as np

from scopepilot.vision.detection import Detection, validate_frame
from scopepilot.vision.model_settings import DEFAULT_NMS_IOU, DEFAULT_SCORE, check_score, nms_iou_of, score_of


class ModelLoadError(RuntimeError):
    """The model file is missing, unreadable or not a YOLO detection export."""


def letterbox(
    image: np.ndarray, new_hw: tuple[int, int], colour: int = 114
) -> tuple[np.ndarray, tuple[float, float], tuple[float, float]]:
    """Resize keeping the aspect ratio and pad to ``new_hw``, as Ultralytics' LetterBox.

    Returns
    -------
    padded : ndarray
        ``new_h × new_w × 3`` image.
    gain : (float, float)
        Scale ``(g_x, g_y)`` from source to letterboxed pixels, per axis after rounding
        the resized size (as Ultralytics' ``scale_boxes``).
    pad : (float, float)
        Left and top padding in letterboxed pixels, such that
        ``src = (letterboxed − pad) / gain``.
    """
    h, w = image.shape[:2]
    nh, nw = new_hw
    r = min(nh / h, nw / w)
    uw, uh = max(int(round(w * r)), 1), max(int(round(h * r)), 1)
    dw, dh = (nw - uw) / 2, (nh - uh) / 2
    resized = cv2.resize(image, (uw, uh), interpolation=cv2.INTER_LINEAR) if (uw, uh) != (w, h) else image
    # Ultralytics splits odd padding this way (round(d ∓ 0.1)); matching it keeps boxes identical
    top, bottom = int(round(dh - 0.1)), int(round(dh + 0.1))
    left, right = int(round(dw - 0.1)), int(round(dw + 0.1))
    padded = cv2.copyMakeBorder(resized, top, bottom, left, right, cv2.BORDER_CONSTANT, value=(colour,) * 3)
    return padded, (uw / w, uh / h), (float(left), float(top))


def _names_from_metadata(meta: dict[str, str], n_classes: int) -> list[str]:
    raw = meta.get("names")
    if raw:
        try:
            names = ast.literal_eval(raw)
            if isinstance(names, dict):
                return [str(names[k]) for k in sorted(names)]
            return [str(x) for x in names]
        except (ValueError, SyntaxError):
            pass
    return [f"class{i}" for i in range(n_classes)]


#: x86 CPU flags of the int8 dot-product instructions ONNX Runtime's U8S8 kernels need to be exact
INT8_DOT_FLAGS = frozenset({"avx512_vnni", "avx_vnni", "amx_int8"})


@functools.lru_cache(maxsize=1)
def _x86_cpu_flags() -> frozenset[str] | None:
    """The CPU's flags on x86 Linux; ``None`` where they cannot be read (other systems, ARM)."""
    if platform.machine().lower() not in ("x86_64", "amd64"):
        return None
    try:
        text = Path("/proc/cpuinfo").read_text()
    except OSError:
        return None
    line = next((ln for ln in text.splitlines() if ln.startswith("flags")), None)
    return frozenset(line.split(":", 1)[1].split()) if line else None


_WARNED_INT8: set[Path] = set()  # once per file and process, not once per detector or worker


def warn_if_int8_unsafe(model_path: Path, meta: dict[str, str], stacklevel: int = 2) -> None:
    """Warn when a file written by ``scopepilot quantize`` will run on an x86 CPU without VNNI.

    There ONNX Runtime computes uint8 × int8 products with an instruction (VPMADDUBSW) that
    saturates its 16-bit pair sums, so the detector's outputs may differ from those measured
    on a VNNI CPU; the float export of the same weights avoids it.
    """
    if "quantization" not in meta or model_path.resolve() in _WARNED_INT8:
        return
    flags = _x86_cpu_flags()
    if flags is not None and not flags & INT8_DOT_FLAGS:
        _WARNED_INT8.add(model_path.resolve())
        warnings.warn(
            f"model '{model_path.name}' is int8 but this x86 CPU has no VNNI instructions: ONNX Runtime's int8 "
            "kernels may saturate here and lose accuracy; use a float export of the same weights (for the "
            "real-trained default scopepilot.vision.REAL_FLOAT_MODEL, `--model .../scopepilot-lite0-real-float.onnx`; "
            "for the render-trained one FLOAT_MODEL, `--model .../scopepilot-nano-384x512-float.onnx`)",
            RuntimeWarning, stacklevel=stacklevel + 1,
        )


class OnnxDetector:
    """Tip-region detector running an Ultralytics ONNX export with ONNX Runtime.

    Parameters
    ----------
    model_path : path
        ``.onnx`` file exported by Ultralytics (``format="onnx"``, no NMS in the graph).
    conf : float
        Confidence threshold in [0, 1].
    iou : float, optional
        IoU threshold of the non-maximum suppression; by default the one the file carries
        (metadata ``scopepilot_nms_iou``, :mod:`scopepilot.vision.model_settings`), else 0.7.
    max_det : int
        Most detections kept per frame.
    threads : int
        ONNX Runtime intra-op threads (2 on the project's 2-core target).
    agnostic : bool
        Class-agnostic NMS (default): one box per tip even when the classes compete, so
        a tip is not counted twice in the fusion. ``False`` is Ultralytics' default
        (class-wise NMS).
    multi_label : bool
        Keep every class whose score passes ``conf`` as its own candidate box, not only the
        best one (default ``False``: one class per box, what the pipeline acts on). ``True``
        with ``agnostic=False`` is how Ultralytics' validator decodes for mAP, so that a
        box whose two class scores are close still counts for its true class.
    score : {"max", "any"}, optional
        A box's confidence when one class is kept per box: ``"max"``, the best class's score
        (Ultralytics'), or ``"any"``, ``1 − Π_c (1 − p_c)``, the chance that it holds some
        instrument (the class reported stays the best one). By default the one the file
        carries (metadata ``scopepilot_score``), else ``"max"``. ``multi_label`` decoding
        scores each class on its own and ignores it.
    spin : bool
        Let idle ONNX Runtime worker threads busy-wait. Fastest on an otherwise idle CPU
        (8.4 vs 11.6 ms per frame with 2 threads on the 2-core target), but 2–3× slower
        when another process holds a core (27 vs 14 ms), so off by default.
    class_names : sequence of str, optional
        Overrides the names stored in the model's metadata.
    """

    def __init__(
        self,
        model_path: str | Path,
        conf: float = 0.25,
        iou: float | None = None,
        max_det: int = 300,
        threads: int = 2,
        class_names: Sequence[str] | None = None,
        spin: bool = False,
        agnostic: bool = True,
        multi_label: bool = False,
        score: str | None = None,
    ) -> None:
        if not 0.0 <= conf <= 1.0 or not (iou is None or 0.0 < iou <= 1.0):
            raise ValueError(f"onnx detector: need 0 <= conf <= 1 and 0 < iou <= 1, got conf={conf}, iou={iou}")
        self._given_score = None if score is None else check_score(score, "onnx detector")
        self.model_path = Path(model_path)
        self.conf, self.max_det, self.threads = float(conf), int(max_det), int(threads)
        self._given_iou = None if iou is None else float(iou)
        if self.threads < 1:
            raise ValueError(f"onnx detector: threads must be >= 1, got {threads}")
        self.spin = bool(spin)
        self.multi_label = bool(multi_label)
        self.agnostic = bool(agnostic)
        self._override_names = list(class_names) if class_names is not None else None
        self._open()
        warn_if_int8_unsafe(self.model_path, self._meta, stacklevel=2)  # at the caller's line; not on unpickling

    def _open(self) -> None:
        import onnxruntime as ort  # noqa: PLC0415  (kept local so pickling stays cheap)

        p = self.model_path
        if not p.is_file():
            raise ModelLoadError(
                f"model file '{p}' not found; pass --model with an .onnx export, or omit it to use the shipped model"
            )
        opts = ort.SessionOptions()
        opts.intra_op_num_threads = self.threads
        opts.inter_op_num_threads = 1
        opts.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL
        opts.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
        opts.log_severity_level = 3
        opts.add_session_config_entry("session.intra_op.allow_spinning", "1" if self.spin else "0")
        try:
            self._session = ort.InferenceSession(str(p), sess_options=opts, providers=["CPUExecutionProvider"])
        except Exception as exc:  # onnxruntime raises several unrelated types for a bad file
            raise ModelLoadError(
                f"model file '{p}' could not be loaded by ONNX Runtime ({type(exc).__name__}: {str(exc)[:200]}); "
                "it must be an ONNX export of an Ultralytics YOLO detector"
            ) from exc
        inp = self._session.get_inputs()[0]
        out = self._session.get_outputs()[0]
        shape = inp.shape
        if len(shape) != 4 or not all(isinstance(s, int) for s in shape[2:]):
            raise ModelLoadError(f"model '{p}': expected a static input (1, 3, H, W), got {shape}")
        if len(out.shape) != 3 or not isinstance(out.shape[1], int) or out.shape[1] < 5:
            raise ModelLoadError(
                f"model '{p}': output shape {out.shape} is not a YOLO detection head (1, 4+C, N); "
                "export a detect model without NMS (Ultralytics format='onnx', nms=False)"
            )
        self._input_name = inp.name
        self.input_hw = (int(shape[2]), int(shape[3]))
        n_classes = int(out.shape[1]) - 4
        meta = self._session.get_modelmeta().custom_metadata_map
        names = self._override_names or _names_from_metadata(meta, n_classes)
        if len(names) != n_classes:
            raise ModelLoadError(f"model '{p}': {n_classes} class channels but {len(names)} class names")
        self._names = names
        self._meta = dict(meta)
        try:  # each setting: the caller's, else the file's own, else Ultralytics' default
            carried_iou, carried_score = nms_iou_of(self._meta), score_of(self._meta)
        except ValueError as exc:
            raise ModelLoadError(f"model '{p}': {exc}") from None
        self.iou = next(x for x in (self._given_iou, carried_iou, DEFAULT_NMS_IOU) if x is not None)
        self.score = next(x for x in (self._given_score, carried_score, DEFAULT_SCORE) if x is not None)

    def __getstate__(self) -> dict[str, Any]:
        state = self.__dict__.copy()
        state.pop("_session", None)  # InferenceSession cannot be pickled; rebuilt on unpickle
        return state

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__dict__.update(state)
        self._open()

    @property
    def class_names(self) -> Sequence[str]:
        return self._names

    def preprocess(self, image_bgr: np.ndarray) -> tuple[np.ndarray, tuple[float, float], tuple[float, float]]:
        """Letterboxed NCHW float32 RGB tensor in [0, 1], the gain and the padding."""
        padded, gain, pad = letterbox(image_bgr, self.input_hw)
        blob = cv2.dnn.blobFromImage(padded, scalefactor=1.0 / 255.0, swapRB=True)  # BGR→RGB, HWC→NCHW
        return blob, gain, pad

    def infer(self, blob: np.ndarray) -> np.ndarray:
        """Raw network output ``(4 + C, N)``."""
        return self._session.run(None, {self._input_name: blob})[0][0]

    def decode(
        self, raw: np.ndarray, gain: tuple[float, float], pad: tuple[float, float], image_wh: tuple[int, int]
    ) -> list[Detection]:
        """Turn raw ``(4 + C, N)`` output into detections in source-image pixels."""
        scores = raw[4:]
        finite = np.all(np.isfinite(raw), axis=0)  # NaN candidates are dropped
        if self.multi_label:
            cls, anchor = np.nonzero((scores > self.conf) & finite)
            conf = scores[cls, anchor]
        else:
            cls = scores.argmax(axis=0)
            if self.score == "any":  # float64: 1 - prod(1 - p) of six scores near 1e-3 keeps its digits
                conf = 1.0 - np.prod(1.0 - scores.astype(np.float64), axis=0)
            else:
                conf = scores[cls, np.arange(scores.shape[1])]
            anchor = np.flatnonzero((conf > self.conf) & finite)
            conf, cls = conf[anchor], cls[anchor]
        if anchor.size == 0:
            return []
        boxes = raw[:4, anchor].T.astype(np.float64)
        # NMS in letterboxed pixels on unclipped boxes, then undo the letterbox and clip:
        # the order Ultralytics uses, so that both keep the same boxes
        rects = np.stack([boxes[:, 0] - boxes[:, 2] / 2, boxes[:, 1] - boxes[:, 3] / 2, boxes[:, 2], boxes[:, 3]], 1)
        if self.agnostic:
            idx = cv2.dnn.NMSBoxes(rects.tolist(), conf.astype(float).tolist(), self.conf, self.iou)
        else:
            idx = cv2.dnn.NMSBoxesBatched(rects.tolist(), conf.astype(float).tolist(), cls.astype(int).tolist(),
                                          self.conf, self.iou)
        idx = np.asarray(idx, dtype=int).reshape(-1)
        idx = idx[np.argsort(-conf[idx], kind="stable")][: self.max_det]
        gx, gy = gain
        w_img, h_img = image_wh
        x1 = np.clip((rects[idx, 0] - pad[0]) / gx, 0, w_img)
        y1 = np.clip((rects[idx, 1] - pad[1]) / gy, 0, h_img)
        x2 = np.clip((rects[idx, 0] + rects[idx, 2] - pad[0]) / gx, 0, w_img)
        y2 = np.clip((rects[idx, 1] + rects[idx, 3] - pad[1]) / gy, 0, h_img)
        conf, cls = conf[idx], cls[idx]
        ok = np.flatnonzero((x2 > x1) & (y2 > y1))  # boxes wholly outside the image vanish
        return [
            Detection.from_xyxy(float(x1[i]), float(y1[i]), float(x2[i]), float(y2[i]),
                                float(min(conf[i], 1.0)), int(cls[i]), self._names[int(cls[i])])
            for i in ok
        ]

    def detect(self, image_bgr: np.ndarray) -> list[Detection]:
        """Tip regions in a BGR frame, in its own pixels.

        Raises
        ------
        FrameError
            If the frame is empty, not uint8 or not 3-channel.
        """
        image_bgr = validate_frame(image_bgr)
        blob, gain, pad = self.preprocess(image_bgr)
        raw = self.infer(blob)
        h, w = image_bgr.shape[:2]
        return self.decode(raw, gain, pad, (w, h))
