"""``scopepilot fit-algorithm-b``: Algorithm B's thresholds fitted on real labelled frames (issue 16)."""

from __future__ import annotations

import json
import math
import shlex
from pathlib import Path
from typing import Optional

import typer
from rich.console import Console
from rich.markup import escape
from rich.table import Table

from scopepilot.cli.app import app
from scopepilot.cli.errors import fail

console = Console(stderr=True, soft_wrap=True)


@app.command(
    "fit-algorithm-b",
    help=(
        "Fit Algorithm B for real frames on the boxes of an Ultralytics data.yaml (a box around each "
        "instrument's working end, no tip point; e.g. `scopepilot dataset import`). Positives are the "
        "label boxes of --split, negatives boxes of the same sizes on tissue away from every instrument box "
        "(glints preferred). A two-stage grid (channel, threshold, k_size, ra_max; then the specular-glint "
        "rejection) keeps at least --keep of the positives yielding a tip and rejects as many negatives as "
        "possible. Writes --out, a YAML file whose perception.algorithm_b section `scopepilot track --config` "
        "reads (the figures in its header comment), and every figure and grid row to --json. --check SPLIT "
        "scores the fitted setting on another split (never used for a choice)."
    ),
)
def fit_algorithm_b(
    data: Path = typer.Option(..., "--data", help="Ultralytics data.yaml with instrument boxes."),
    split: str = typer.Option("train", "--split", help="The split to fit on."),
    out: Path = typer.Option(..., "--out", "-o", help="YAML to write: the perception section of track --config."),
    json_out: Optional[Path] = typer.Option(None, "--json", help="Every figure and grid row; default: OUT's name with .fit.json."),
    check: list[str] = typer.Option([], "--check", help="A split to score the fitted setting on (repeatable; e.g. val)."),
    keep: float = typer.Option(0.98, "--keep", help="Share of the positives that must yield a tip, in (0, 1]."),
    seed: int = typer.Option(0, "--seed", help="Seed of the negatives' placement among equally glinty positions."),
    max_frames: Optional[int] = typer.Option(None, "--max-frames", min=1, help="Read only the first N frames of each split (a quick run)."),
) -> None:
    from scopepilot.cli.track import read_yaml_mapping

    if not data.is_file():
        fail(f"--data: data file '{data}' not found" if not data.exists() else f"--data: {data} is a folder, not a data.yaml")
    read_yaml_mapping(data, f"--data {data}", "data file")
    if not (math.isfinite(keep) and 0.0 < keep <= 1.0):
        fail(f"--keep: must be a share in (0, 1], got {keep}")
    if split in check:
        fail(f"--check: '{split}' is the split the fit chooses on; check on another split (e.g. val)")
    json_out = json_out or out.with_name(out.stem + ".fit.json")
    _check_outputs(out, json_out, data)
    train = _samples(data, split, seed, max_frames)
    checked = {s: _samples(data, s, seed, max_frames) for s in dict.fromkeys(check)}
    result = _fit(train, keep)
    command = _command(data, split, out, json_out, check, keep, seed, max_frames)
    report = _report(command, data, split, keep, seed, max_frames, train, result, checked)
    _write(out, _yaml_text(report, result.cfg), "--out")
    _write(json_out, json.dumps(report, indent=2, allow_nan=False) + "\n", "--json")
    _print(report)
    console.print(escape(f"→ {out}, {json_out}"))


def _check_outputs(out: Path, json_out: Path, data: Path) -> None:
    """Refuse, before any work, outputs that are the data file, folders, unwritable, or each other."""
    from scopepilot.outputs import OutputError, check_output_file

    try:
        check_output_file(out, "--out", inputs=[data])
        check_output_file(json_out, "--json", inputs=[data, out])
    except OutputError as exc:
        fail(str(exc))


def _samples(data: Path, split: str, seed: int, max_frames: int | None):
    from scopepilot.vision.algorithm_b_fit import collect_samples

    console.print(escape(f"reading split '{split}' of {data} …"))
    try:
        s = collect_samples(data, split, seed=seed, max_frames=max_frames)
    except (ValueError, OSError) as exc:
        fail(f"--data {data}: {exc}")
    if not s.positives:
        fail(f"--data {data}: split '{split}' has no instrument box (labels/{split}/*.txt rows 'cls cx cy w h')")
    return s


def _fit(train, keep: float):
    from scopepilot.vision.algorithm_b_fit import fit

    console.print(escape(f"fitting on {len(train.positives)} positives and {len(train.negatives)} negatives …"))

    def progress(i: int, n: int) -> None:
        if i == n or i % 25 == 0:
            console.print(escape(f"  {i}/{n} settings"))

    return fit(train, keep=keep, on_trial=progress)


def _command(data: Path, split: str, out: Path, json_out: Path, check: list[str], keep: float, seed: int,
             max_frames: int | None) -> str:
    """The command line that gives this result (every option that changes it)."""
    args = ["scopepilot", "fit-algorithm-b", "--data", str(data), "--split", split, "--out", str(out), "--json", str(json_out)]
    args += [a for c in dict.fromkeys(check) for a in ("--check", c)]
    args += ["--keep", f"{keep:g}", "--seed", str(seed)] + (["--max-frames", str(max_frames)] if max_frames else [])
    return " ".join(shlex.quote(a) for a in args)


def _report(command: str, data: Path, split: str, keep: float, seed: int, max_frames, train, result, checked: dict) -> dict:
    """Everything the run found, JSON-ready."""
    from scopepilot.vision.algorithm_b import AlgorithmBConfig
    from scopepilot.vision.algorithm_b_fit import GLINT_GRID, GLINT_SHARES, NOMINAL_GLINT, SEGMENTATION_GRID, config_dict, evaluate

    return {
        "command": command,
        "data": str(data), "split": split, "keep": keep, "seed": seed, "max_frames": max_frames,
        "grid": {"segmentation": SEGMENTATION_GRID, "nominal_glint": NOMINAL_GLINT, "glint": GLINT_GRID,
                 "max_glint_share": GLINT_SHARES},
        "algorithm_b": config_dict(result.cfg),
        "fit": {"split": split, "frames": train.frames, "negatives_not_placed": train.negatives_not_placed, **result.figures},
        "checks": {s: evaluate(samples, result.cfg) for s, samples in checked.items()},
        "baselines": {"default": evaluate(train, AlgorithmBConfig()), "rendered": evaluate(train, AlgorithmBConfig.rendered())},
        "stage1": [t.row() for t in result.stage1],
        "stage2": [t.row() for t in result.stage2],
    }


def _pct(x) -> str:
    return "–" if x is None else f"{100 * x:.1f} %"


def _px(q: dict) -> str:
    return "–" if q["median"] is None else f"{q['median']:.1f} px (p90 {q['p90']:.1f})"


def _summary_lines(report: dict) -> list[str]:
    """One line per split: the figures the header comment and the console show."""
    lines = []
    for f in [report["fit"], *report["checks"].values()]:
        lines.append(
            f"{f['split']}: {f['positives_with_tip']}/{f['positives']} positives with a tip ({_pct(f['positive_keep'])}), "
            f"{f['negatives_rejected']}/{f['negatives']} negatives rejected ({_pct(f['negative_reject'])}; "
            f"with a glint {_pct(f['negative_with_glint_reject'])}); barycenter from box centre median "
            f"{_px(f['barycenter_offset_px'])}, on non-tissue pixels (colour proxy) {_pct(f['barycenter_on_non_tissue'])}")
    return lines


def _yaml_text(report: dict, cfg) -> str:
    """The ``perception`` section with the figures as a header comment."""
    import yaml

    head = [f"Algorithm B fitted on real frames: {report['command']}",
            *_summary_lines(report), "every figure and the grid: the sibling .fit.json (or --json)"]
    body = yaml.safe_dump({"perception": {"algorithm_b": report["algorithm_b"]}}, sort_keys=False)
    return "".join(f"# {line}\n" for line in head) + body


def _write(path: Path, text: str, option: str) -> None:
    from scopepilot.outputs import atomic_write_text

    try:
        atomic_write_text(path, text)  # whole or not at all
    except OSError as exc:
        fail(f"{option}: {path} could not be written ({exc.strerror or exc})", code=1)


def _print(report: dict) -> None:
    table = Table(title="Algorithm B fitted (barycenter position on non-tissue is a colour proxy)")
    for col in ("split", "positives with a tip", "negatives rejected", "with a glint", "offset (median, p90)", "on non-tissue"):
        table.add_column(col)
    for f in [report["fit"], *report["checks"].values(), *({**v, "split": f"{report['split']}, {k} setting"} for k, v in report["baselines"].items())]:
        table.add_row(escape(str(f["split"])), f"{f['positives_with_tip']}/{f['positives']} ({_pct(f['positive_keep'])})",
                      f"{f['negatives_rejected']}/{f['negatives']} ({_pct(f['negative_reject'])})",
                      _pct(f["negative_with_glint_reject"]), _px(f["barycenter_offset_px"]), _pct(f["barycenter_on_non_tissue"]))
    console.print(table)
    console.print(escape("algorithm_b: " + ", ".join(f"{k}={v}" for k, v in report["algorithm_b"].items())))
