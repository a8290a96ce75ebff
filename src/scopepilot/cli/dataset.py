"""``scopepilot dataset render``: a YOLO data set of instrument tips rendered from a scenario;
``scopepilot dataset import``: labelled real frames (VOC, COCO, YOLO) converted into that layout."""

from __future__ import annotations

from pathlib import Path
from typing import Optional

import typer
from rich.console import Console
from rich.markup import escape
from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn, TimeRemainingColumn

from scopepilot.cli.app import app
from scopepilot.cli.errors import fail, validation_message

console = Console(stderr=True)

dataset_app = typer.Typer(help="Training and validation data for the tip detector: rendered, or imported from "
                                   "labelled real frames.", no_args_is_help=True)
app.add_typer(dataset_app, name="dataset")


@dataset_app.command("render", help="""Render a YOLO-format tip data set from a scenario's MuJoCo scene.

Each frame places the laparoscope at a random pose under the scenario's RCM (near the
instruments), moves the instruments along their trajectories (plus jitter) and renders
colour, depth and segmentation. Labels come from the segmentation and depth: a tip box
(the jaws) per visible instrument in labels/ (detection format, what `scopepilot
train` reads) and the tip keypoint with its visibility in keypoints/ (YOLO-pose format:
0 outside the image, 1 hidden by tissue or an instrument, 2 visible). --randomize varies
textures, lights, colours and the optical effects (defocus, glints, smoke, noise, motion
blur) for training; --vary-geometry also moves the instruments and their trocars relative
to the scope, so that one scenario shows them at many places and angles. The same --seed
gives the same data set. Writes data.yaml, a
train/val split, meta/*.json (every tip) and preview.png (a mosaic of the first frames).

Give --scenario and --scenario-file several times (and together) to mix scenarios in one
data set: each renders --frames frames, named after it (IV-D_00000.jpg ...), the k-th
(built-ins first, then files, in the order given) with seed --seed + k, and gets its own
dataset-NAME.json and preview-NAME.png. --scenario defaults to IV-D only when no
--scenario-file is given.""")
def render(
    scenario: list[str] = typer.Option([], "--scenario", "-s", show_default="IV-D when no --scenario-file",
                                       help="Built-in scenario: F2, IV-A, IV-B, IV-C, IV-D, IV-E (repeat to mix)."),
    scenario_file: list[Path] = typer.Option([], "--scenario-file", "-f",
                                             help="Your own scenario YAML (repeat to mix; adds to --scenario)."),
    frames: int = typer.Option(200, "--frames", "-n", min=1, help="Number of frames."),
    out: Path = typer.Option(Path("runs/dataset"), "--out", "-o", help="Output folder."),
    seed: int = typer.Option(0, help="Random seed (same seed, same data set)."),
    val_fraction: float = typer.Option(0.2, min=0.0, max=0.95, help="Share of frames in the validation split."),
    randomize: bool = typer.Option(True, "--randomize/--no-randomize",
                                   help="Domain randomization and random optical effects."),
    texture_seed: int = typer.Option(0, help="Tissue texture seed of the base scene (before randomization)."),
    vary_geometry: bool = typer.Option(False, "--vary-geometry/--scenario-geometry",
                                       help="Geometry randomization for training: per frame, every tip moved together "
                                            "by up to 40 mm sideways and 30 mm up or down, the instruments' trocars "
                                            "turned up to 60° about the RCM and moved 30 % in or out."),
    classes: Optional[str] = typer.Option(None, "--classes", show_default="alternating grasper, scissors, grasper ...",
                                          help="Instrument classes, comma-separated: one name for every instrument "
                                               "(e.g. scissors, to add examples of a weak class), or one per "
                                               "instrument of each scenario, in its order."),
) -> None:
    from scopepilot.render.dataset import VARY_GEOMETRY, DatasetConfig, render_dataset
    from scopepilot.render.scene import SceneConfig
    from scopepilot.sim.scenario import ScenarioError, builtin_scenario, load_scenario

    try:
        names = scenario or ([] if scenario_file else ["IV-D"])
        scenarios = [builtin_scenario(n) for n in names] + [load_scenario(f) for f in scenario_file]
        seen: dict[str, str] = {}
        for sc, given in zip(scenarios, [*names, *map(str, scenario_file)]):
            if sc.name in seen:
                # files are named after the scenario: a second one would overwrite the first
                raise ValueError(f"scenario name {sc.name!r} is given twice ({seen[sc.name]} and {given}); "
                                 "mix scenarios with different `name:` fields")
            seen[sc.name] = given
        geometry = VARY_GEOMETRY if vary_geometry else {}
        cfgs = [DatasetConfig(frames=frames, seed=seed + k, val_fraction=val_fraction, randomize=randomize,
                              scene=SceneConfig(texture_seed=texture_seed + k, classes=_classes(classes, sc)),
                              **geometry)
                for k, sc in enumerate(scenarios)]
    except (ScenarioError, ValueError) as err:
        fail(str(err))
    _check_dataset_out(out, scenario_file)
    mixed = len(scenarios) > 1
    for sc, cfg in zip(scenarios, cfgs):
        with Progress(TextColumn("{task.description}"), BarColumn(), TextColumn("{task.completed}/{task.total} frames"),
                      TimeElapsedColumn(), TimeRemainingColumn(), console=console) as progress:
            task = progress.add_task(f"rendering {sc.name}", total=frames)
            summary = render_dataset(sc, out, cfg, progress=lambda done, total: progress.update(task, completed=done),
                                     prefix=f"{sc.name}_" if mixed else "")
        f, t = summary["frames"], summary["tips"]
        console.print(escape(f"{sc.name}: {f['train']} train + {f['val']} val frames, {summary['boxes']} tip boxes; "
                             f"tips visible {t['visible']}, hidden {t['hidden']}, outside {t['outside']}"))
    print(f"data: {out / 'data.yaml'}")
    print(f"preview: {out / ('preview-' + scenarios[0].name + '.png' if mixed else 'preview.png')}")


def _check_dataset_out(out: Path, scenario_files: list[Path]) -> None:
    """Refuse, before any rendering, an --out that is a file, unwritable, or one of the scenario files."""
    from scopepilot.outputs import OutputError, check_output_dir

    try:
        check_output_dir(out, "--out", inputs=scenario_files)
    except OutputError as err:
        fail(str(err))


def _classes(option: str | None, scenario) -> list[str] | None:
    """``--classes`` as the scene's class per instrument (None keeps the scene's alternation)."""
    if option is None:
        return None
    from scopepilot.render.scene import CLASS_NAMES

    names = [c.strip() for c in option.split(",") if c.strip()]
    for c in names:
        if c not in CLASS_NAMES:
            raise ValueError(f"--classes: unknown class {c!r}; choose from {', '.join(CLASS_NAMES)}")
    n = len(scenario.instruments)
    if len(names) == 1:
        return names * n
    if len(names) != n:
        raise ValueError(f"--classes: scenario {scenario.name!r} has {n} instruments, got {len(names)} classes "
                         f"({option}); give one class for all or one per instrument")
    return names


@dataset_app.command("eval", help="""Tip localization of a detector on a rendered data set.

Runs detector → Algorithm B on every frame of --split and matches each visible true tip
(meta/*.json) to the nearest barycenter within --match-px: prints the median and 90th
percentile distance (px) and the recall, against two truths: barycenter_* against the
centroid of the tip's rendered jaws (what Algorithm B estimates) and tip_* against the
keypoint (the projected 3-D centre of the jaws; about 12 px from that centroid in
perspective, even for a perfect segmentation). Algorithm B runs with --threshold on the
--channel image (default: Otsu on the metal channel, the darkest colour channel less half
the chroma: the setting for rendered views). Box mAP comes from `scopepilot detect-eval`.""")
def evaluate(
    data: Path = typer.Option(..., "--data", "-d", help="Folder written by `scopepilot dataset render`."),
    model: Optional[Path] = typer.Option(None, help="ONNX detector; default: the shipped model."),
    split: str = typer.Option("val", help="train or val."),
    match_px: float = typer.Option(25.0, min=1.0, help="Largest distance (px) that counts as finding a tip."),
    threshold: Optional[str] = typer.Option(None, show_default="otsu, as AlgorithmBConfig.rendered()",
                                            help="Algorithm B threshold: otsu, or fixed (the seed's 125–255)."),
    channel: Optional[str] = typer.Option(None, show_default="metal, as AlgorithmBConfig.rendered()",
                                          help="Algorithm B gray image: metal, min_rgb, or luma (the seed)."),
) -> None:
    import json

    from pydantic import ValidationError

    from scopepilot.render.evaluate import evaluate_tips
    from scopepilot.vision.algorithm_b import AlgorithmBConfig

    try:
        given = {k: v for k, v in (("threshold", threshold), ("channel", channel)) if v is not None}
        # the options left out keep the rendered setting, so the default lives in one place
        alg_b = AlgorithmBConfig(**{**AlgorithmBConfig.rendered().model_dump(), **given})
    except ValidationError as err:
        fail(validation_message(err, rename={"threshold": "--threshold", "channel": "--channel"}))
    try:
        result = evaluate_tips(data, model, split=split, match_px=match_px, algorithm_b=alg_b)
    except (FileNotFoundError, ValueError, RuntimeError) as err:
        fail(str(err))
    print(json.dumps(result, indent=2))


EXIT_INTERRUPTED = 130


@dataset_app.command("import", help="""Convert labelled real frames (Pascal VOC, COCO or YOLO) into the YOLO layout `scopepilot train` reads.

Writes DIR/images/{train,val,test}/NAME.jpg (hard links to the source frames when on the
same file system, else copies; --copy always copies), DIR/labels/{split}/NAME.txt (one
`cls cx cy w h` row per box, normalised to that frame's own size), DIR/data.yaml and
DIR/import.json (the class mapping, the groups of each split, frame and box counts per
split and class, dropped and clipped boxes, and `status`). The source is never modified.

--classes names every source class in output order: CLASS keeps it, CLASS=NEW renames
(several may merge), CLASS=drop drops its boxes (the frame stays). A source class it does
not name is refused.

Frames are split by group (the video), never by frame: --group (a regular expression with
one capture group, searched in the file name; default: the prefix before the first
underscore, v01_000025.jpg → v01), and --train/--val/--test list whole groups (ranges
allowed: v01-v06). A group in two splits is refused; a group in none is refused unless
--rest says where it goes. A YOLO source with images/train and images/val keeps its split
when no list is given, and is refused when one group is in both.

Each frame's size is read from its annotation and checked against the image file (a
mismatch is refused, naming the file); boxes beyond the image are clipped and counted,
boxes of zero area dropped and counted; NaN and swapped corners are refused. Ctrl-C or
SIGTERM leaves import.json with "status": "interrupted" and no data.yaml (exit 130).""")
def import_(
    source: Path = typer.Argument(..., metavar="SOURCE", help="VOC folder (Annotations/, JPEGImages/), COCO JSON file or folder, "
                                            "or YOLO folder (images/, labels/, data.yaml)."),
    fmt: str = typer.Option(..., "--format", help="Source format: voc, coco or yolo."),
    classes: str = typer.Option(..., "--classes", help="Every source class, in output order: CLASS, CLASS=NEW or "
                                                       "CLASS=drop, comma-separated."),
    out: Path = typer.Option(..., "--out", "-o", help="Output folder (outside SOURCE)."),
    group: Optional[str] = typer.Option(None, "--group", show_default="^([^_]+)_, the prefix before the first _",
                                        help="Regular expression with one capture group: the video of a file name."),
    train: Optional[str] = typer.Option(None, "--train", help="Groups of the training split (v01-v06,v09)."),
    val: Optional[str] = typer.Option(None, "--val", help="Groups of the validation split."),
    test: Optional[str] = typer.Option(None, "--test", help="Groups of the test split (optional)."),
    rest: str = typer.Option("error", "--rest", help="Groups in no list: error, drop, train, val or test."),
    link: bool = typer.Option(True, "--link/--copy", help="Hard-link the images when possible, or always copy."),
) -> None:
    from scopepilot.datasets.classes import ClassMap
    from scopepilot.datasets.importer import FORMATS, plan_import
    from scopepilot.datasets.records import DatasetError
    from scopepilot.datasets.split import REST_CHOICES, SplitSpec
    from scopepilot.outputs import sigterm_as_interrupt

    if fmt not in FORMATS:
        fail(f"--format: {fmt!r} is not one of {', '.join(FORMATS)}")
    if rest not in REST_CHOICES:
        fail(f"--rest: {rest!r} is not one of {', '.join(REST_CHOICES)}")
    if not source.exists():
        fail(f"SOURCE: {source} does not exist")
    _check_import_out(out, source, fmt)
    try:
        with sigterm_as_interrupt():
            plan = plan_import(source, fmt, ClassMap.parse(classes), SplitSpec(train, val, test, rest), group)
    except DatasetError as err:
        fail(str(err))
    except KeyboardInterrupt:
        fail(f"interrupted while reading {source}; nothing was written", code=EXIT_INTERRUPTED)
    report = _write_import(plan, out, link)
    _print_summary(report)
    if report["status"] == "interrupted":
        console.print(f"[yellow]interrupted[/yellow] {escape(_partial_note(report, out))}")
        raise typer.Exit(code=EXIT_INTERRUPTED)
    if report["status"] == "failed":
        fail(f"writing into {out} failed: {report.get('error')}; {_partial_note(report, out)}", code=1)
    print(f"data: {report['data_yaml']}")


def _check_import_out(out: Path, source: Path, fmt: str) -> None:
    """Refuse an --out that is SOURCE, lies inside it, or would clear SOURCE's own files."""
    from scopepilot.datasets.importer import source_root
    from scopepilot.outputs import OutputError, check_output_dir

    root = source_root(source, fmt)  # a COCO file's images lie beside it or above annotations/
    try:
        check_output_dir(out, "--out", inputs=[root])
    except OutputError as err:
        fail(str(err))
    owned = [out / sub for sub in ("images", "labels")]
    src = source.resolve()
    if any(o.resolve() == src or o.resolve() in src.parents for o in owned):
        fail(f"--out: SOURCE {source} lies inside {out}'s images/ or labels/, which an import clears; "
             "choose another output folder")


def _write_import(plan, out: Path, link: bool) -> dict:
    """Write the plan under the output lock with a progress bar; SIGTERM is a Ctrl-C there."""
    from scopepilot.datasets.importer import write_import
    from scopepilot.datasets.records import DatasetError
    from scopepilot.outputs import OutputError, OutputLock, sigterm_as_interrupt

    try:
        with OutputLock(out), sigterm_as_interrupt(), \
                Progress(TextColumn("{task.description}"), BarColumn(), TextColumn("{task.completed}/{task.total} frames"),
                         TimeElapsedColumn(), console=console) as progress:
            task = progress.add_task("writing", total=len(plan.frames))
            return write_import(plan, out, link, progress=lambda done, total: progress.update(task, completed=done))
    except (OutputError, DatasetError) as err:
        fail(str(err))
    except OSError as err:
        fail(f"--out: cannot prepare {out}: {err}")
    except KeyboardInterrupt:  # while clearing the folder or writing import.json: each file whole or absent
        fail(f"interrupted while preparing {out}; it holds no data.yaml", code=EXIT_INTERRUPTED)


def _partial_note(report: dict, out: Path) -> str:
    return (f"{report['frames_written']} of {sum(s['frames'] for s in report['splits'].values())} frames written "
            f"into {out}; no data.yaml, status in {out / 'import.json'}. Run the import again")


def _print_summary(report: dict) -> None:
    """The per-split table (groups, frames, boxes per class) and the dropped and clipped counts.

    Plain text, not a Rich table: Rich shrinks its columns to an 80-column pipe and cuts the
    class names, and this table is read in logs."""
    names = list(report["names"].values())
    header = ["split", "groups", "frames", *names, "boxes"]
    rows = [[split, _short_groups(s["groups"]), s["frames"], *(s["boxes"][n] for n in names), s["boxes_total"]]
            for split, s in report["splits"].items()]
    widths = [max(len(str(c)) for c in col) for col in zip(header, *rows)]
    for row in (header, *rows):
        print("  ".join(str(c).ljust(w) if k < 2 else str(c).rjust(w) for k, (c, w) in enumerate(zip(row, widths))))
    dropped = report["dropped"]
    by_class = ", ".join(f"{c} {n}" for c, n in dropped["boxes_by_class"].items()) or "none"
    line = (f"dropped boxes: {by_class} (--classes), {dropped['degenerate_boxes']} of zero area; "
            f"clipped to the image: {report['clipped_boxes']}")
    if dropped["groups"]:
        line += "; groups left out (--rest drop): " + ", ".join(f"{g} ({n} frames)" for g, n in dropped["groups"].items())
    for key, n in report["notes"].items():
        line += f"; {key.replace('_', ' ')}: {n}"
    if report["classes_not_found"]:
        line += "; named in --classes but not in the source: " + ", ".join(report["classes_not_found"])
    print(line)


def _short_groups(groups: list[str]) -> str:
    """``v01…v06`` for a long list, the names otherwise."""
    return ",".join(groups) if len(groups) <= 3 else f"{groups[0]}…{groups[-1]} ({len(groups)})"
