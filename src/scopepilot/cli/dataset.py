"""``scopepilot dataset render``: a YOLO data set of instrument tips rendered from a scenario."""

from __future__ import annotations

from pathlib import Path
from typing import Optional

import typer
from rich.console import Console
from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn, TimeRemainingColumn

from scopepilot.cli.app import app

console = Console(stderr=True)

dataset_app = typer.Typer(help="Rendered training and validation data for the tip detector.", no_args_is_help=True)
app.add_typer(dataset_app, name="dataset")


@dataset_app.command("render", help="""Render a YOLO-format tip data set from a scenario's MuJoCo scene.

Each frame places the laparoscope at a random pose under the scenario's RCM (near the
instruments), moves the instruments along their trajectories (plus jitter) and renders
colour, depth and segmentation. Labels come from the segmentation and depth: a tip box
(jaws and collar) per visible instrument in labels/ (detection format, what `scopepilot
train` reads) and the tip keypoint with its visibility in keypoints/ (YOLO-pose format:
0 outside the image, 1 hidden by tissue or an instrument, 2 visible). --randomize varies
textures, lights, colours and the optical effects (defocus, glints, smoke, noise, motion
blur) for training. The same --seed gives the same data set. Writes data.yaml, a
train/val split, meta/*.json (every tip) and preview.png (a mosaic of the first frames).""")
def render(
    scenario: str = typer.Option("IV-D", "--scenario", "-s", help="Built-in scenario: F2, IV-A, IV-B, IV-C, IV-D, IV-E."),
    scenario_file: Optional[Path] = typer.Option(None, "--scenario-file", "-f", help="Your own scenario YAML."),
    frames: int = typer.Option(200, "--frames", "-n", min=1, help="Number of frames."),
    out: Path = typer.Option(Path("runs/dataset"), "--out", "-o", help="Output folder."),
    seed: int = typer.Option(0, help="Random seed (same seed, same data set)."),
    val_fraction: float = typer.Option(0.2, min=0.0, max=0.95, help="Share of frames in the validation split."),
    randomize: bool = typer.Option(True, "--randomize/--no-randomize",
                                   help="Domain randomization and random optical effects."),
    texture_seed: int = typer.Option(0, help="Tissue texture seed of the base scene (before randomization)."),
) -> None:
    from scopepilot.render.dataset import DatasetConfig, render_dataset
    from scopepilot.render.scene import SceneConfig
    from scopepilot.sim.scenario import ScenarioError, builtin_scenario, load_scenario

    try:
        sc = load_scenario(scenario_file) if scenario_file is not None else builtin_scenario(scenario)
        cfg = DatasetConfig(frames=frames, seed=seed, val_fraction=val_fraction, randomize=randomize,
                            scene=SceneConfig(texture_seed=texture_seed))
    except (ScenarioError, ValueError) as err:
        console.print(f"[red]error:[/red] {err}")
        raise typer.Exit(code=2)
    with Progress(TextColumn("{task.description}"), BarColumn(), TextColumn("{task.completed}/{task.total} frames"),
                  TimeElapsedColumn(), TimeRemainingColumn(), console=console) as progress:
        task = progress.add_task(f"rendering {sc.name}", total=frames)
        summary = render_dataset(sc, out, cfg, progress=lambda done, total: progress.update(task, completed=done))
    f, t = summary["frames"], summary["tips"]
    console.print(f"{f['train']} train + {f['val']} val frames, {summary['boxes']} tip boxes; tips visible "
                  f"{t['visible']}, hidden {t['hidden']}, outside {t['outside']}")
    print(f"data: {out / 'data.yaml'}")
    print(f"preview: {out / 'preview.png'}")


@dataset_app.command("eval", help="""Tip localization of a detector on a rendered data set.

Runs detector → Algorithm B on every frame of --split and matches each visible true tip
(meta/*.json) to the nearest barycenter within --match-px: prints the median and 90th
percentile distance (px) and the recall. Box mAP comes from `scopepilot detect-eval`.""")
def evaluate(
    data: Path = typer.Option(..., "--data", "-d", help="Folder written by `scopepilot dataset render`."),
    model: Optional[Path] = typer.Option(None, help="ONNX detector; default: the shipped model."),
    split: str = typer.Option("val", help="train or val."),
    match_px: float = typer.Option(25.0, min=1.0, help="Largest distance (px) that counts as finding a tip."),
) -> None:
    import json

    from scopepilot.render.evaluate import evaluate_tips

    try:
        result = evaluate_tips(data, model, split=split, match_px=match_px)
    except (FileNotFoundError, ValueError, RuntimeError) as err:
        console.print(f"[red]error:[/red] {err}")
        raise typer.Exit(code=2)
    print(json.dumps(result, indent=2))
