"""``scopepilot params``: Appendix G's recommended r, R, K and V_max for an image size.

Also holds ``pixels_option``, the ``--width``/``--height`` option ``params`` and ``stats`` share.
"""

from __future__ import annotations

from pathlib import Path
from typing import Optional

import typer

from scopepilot.cli.app import app
from scopepilot.cli.errors import fail
from scopepilot.cli.options import choice_parser, int_parser
from scopepilot.clinical.records import MAX_IMAGE_PX


def pixels_option(option: str, help_text: str, default=...):
    """A ``--width``/``--height`` option: a whole number of pixels, 1 to MAX_IMAGE_PX."""
    return typer.Option(default, option, help=help_text, metavar="PX",
                        parser=int_parser(option, 1, MAX_IMAGE_PX, "pixels"))


RATIO_50 = ("percentile", "mean")


@app.command(
    "params",
    help=(
        "Recommended ranges of the speed-law parameters (seed 001, Appendix G) for an image "
        "of WIDTH x HEIGHT px. With D = sqrt((W/2)^2 + (H/2)^2): "
        "ratio_0.02*D <= r <= ratio_0.5*D and r < R <= ratio_0.98*D, the ratios taken from "
        "the ratio row of a Table-I-like table: by default seed 001's Table I (shipped), "
        "cumulative case, 'Total' row (0.06, 0.38, 0.74). Also prints the advice on K "
        "(0 < K < 10, little effect) and V_max (above the fastest instrument tip; the seed "
        "bounds tip speed by 300 mm/s). The advice stays in the image: a --table whose "
        "ratio row exceeds 1 (tips outside the image) is refused. Bad input is a one-line "
        "error (exit code 2). Example: scopepilot params --width 1920 --height 1080"
    ),
)
def params(
    width: int = pixels_option("--width", f"Image width in pixels (2*u0), 1 to {MAX_IMAGE_PX}."),
    height: int = pixels_option("--height", f"Image height in pixels (2*v0), 1 to {MAX_IMAGE_PX}."),
    table: Optional[Path] = typer.Option(
        None, "--table",
        help="A table.csv written by `scopepilot stats` (your own recordings) instead of "
             "seed 001's Table I."),
    case: Optional[str] = typer.Option(
        None, "--case",
        help="Row's case: 'cumulative' (default), '1'..'4' (frames with exactly k "
             "instruments), or the case name as printed."),
    instrument: Optional[str] = typer.Option(
        None, "--instrument",
        help="Row's instrument class as printed (e.g. 'Bipolar forceps'); default the "
             "case's Total / Sub-total row."),
    ratio_50: str = typer.Option(
        "percentile", "--ratio-50", metavar="[percentile|mean]",
        parser=choice_parser("--ratio-50", RATIO_50),
        help="Which statistic is ratio_0.5: the 50th percentile or the mean (the seed allows "
             "either; they differ for some rows)."),
    as_json: bool = typer.Option(False, "--json", help="Print the result as JSON."),
) -> None:
    from scopepilot.clinical.appendix_g import advice_text, recommend_parameters
    from scopepilot.clinical.table1 import TableError, load_table

    try:
        advice = recommend_parameters(load_table(table), width, height, case=case,
                                      instrument=instrument, ratio_50=ratio_50)
    except TableError as e:
        fail(str(e))
    typer.echo(advice.model_dump_json(indent=2) if as_json else advice_text(advice))
