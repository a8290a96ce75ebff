"""What ``--model`` means: a detector's name (``real``, ``rendered``, ``synthetic``) or a file.

| name | file | trained on |
|---|---|---|
| ``real`` | :data:`~scopepilot.vision.REAL_MODEL` | real laparoscopic frames (m2cai16-tool-locations); its weights carry the data's CC BY-NC-SA 4.0 terms |
| ``rendered`` | :data:`~scopepilot.vision.SHIPPED_MODEL` | rendered endoscope views; free of any data licence |
| ``synthetic`` | :data:`~scopepilot.vision.SYNTHETIC_MODEL` | the 2-D generator of the tests |

Anything else is a path (``./real`` is the file named ``real``). The commands that read real
video (``track``, ``stats`` on video, ``real-demo``) default to ``real``; until its file is
installed their default falls back to ``rendered`` with a one-line warning
(:attr:`ModelChoice.fallback`). Asking for ``real`` by name while it is missing is an error:
a result on the render-trained model must never pass for one on the real-trained model.
"""

from __future__ import annotations

import sys
from dataclasses import dataclass
from pathlib import Path

#: the names ``--model`` accepts besides a path
MODEL_NAMES = ("real", "rendered", "synthetic")
#: how the option reads in ``--help``
MODEL_METAVAR = "real|rendered|synthetic|PATH"
#: the help text every command with a real-video default shares
MODEL_HELP = ("Detector: 'real' (trained on real m2cai16 frames; its weights carry the data's CC BY-NC-SA 4.0 "
              "non-commercial, share-alike terms), 'rendered' (trained on renders, free of those terms), "
              "'synthetic' (the tests' generator), or an ONNX file.")

_WARNED: set[str] = set()


class ModelNameError(ValueError):
    """A named model that is not installed; the message names the file and the alternatives."""


@dataclass(frozen=True)
class ModelChoice:
    """The detector file a ``--model`` value resolves to.

    Attributes
    ----------
    path : Path
        The ONNX file to load (not checked for a path the user gave: loading names the problem).
    name : str or None
        The model's name (``"real"``, ``"rendered"``, ``"synthetic"``); ``None`` for a path.
    fallback : str or None
        One line saying why another model than the default is used (the real-trained one is
        not installed); ``None`` when none was substituted.
    """

    path: Path
    name: str | None
    fallback: str | None = None


def model_paths() -> dict[str, Path]:
    """Each name's file, read from :mod:`scopepilot.vision` on every call (tests may point them elsewhere)."""
    import scopepilot.vision as vision

    return {"real": vision.REAL_MODEL, "rendered": vision.SHIPPED_MODEL, "synthetic": vision.SYNTHETIC_MODEL}


def fallback_note(real: Path) -> str:
    """The warning when the default ``real`` model is missing."""
    return (f"the real-trained detector {real.name} is not installed in {real.parent}; using the render-trained "
            "detector (--model rendered), which misses most instruments on real surgery")


def resolve_model(spec: str | Path | None, default: str = "real") -> ModelChoice:
    """The detector ``spec`` names; ``default`` (a name) when ``spec`` is ``None``.

    Raises
    ------
    ModelNameError
        When ``spec`` names a model whose file is not installed.
    ValueError
        When ``default`` is no model name (a programming error).
    """
    paths = model_paths()
    if default not in paths:
        raise ValueError(f"default model must be one of {', '.join(MODEL_NAMES)}, got {default!r}")
    if spec is None:
        return _default_choice(default, paths)
    text = str(spec)
    if text not in paths:
        return ModelChoice(Path(spec), None)
    if not paths[text].is_file():
        raise ModelNameError(f"the '{text}' detector {paths[text]} is not installed; leave --model out for the "
                             "default, or pass --model rendered or an ONNX file")
    return ModelChoice(paths[text], text)


def _default_choice(default: str, paths: dict[str, Path]) -> ModelChoice:
    """The default model, or the rendered one (with the reason) while the real-trained file is missing."""
    if default == "real" and not paths["real"].is_file():
        return ModelChoice(paths["rendered"], "rendered", fallback_note(paths["real"]))
    return ModelChoice(paths[default], default)


def default_model_path(default: str = "real") -> Path:
    """The file the default ``default`` resolves to now (the rendered one while ``real`` is missing)."""
    return resolve_model(None, default).path


def warn_once(message: str) -> None:
    """Print ``warning: message`` on stderr once per process (a library path with no CLI console)."""
    if message in _WARNED:
        return
    _WARNED.add(message)
    print(f"warning: {message}", file=sys.stderr, flush=True)
