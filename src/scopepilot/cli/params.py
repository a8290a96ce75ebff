"""``scopepilot params``: Appendix G's recommended r, R, K and V_max for an image size."""

from __future__ import annotations

from enum import Enum
from pathlib import Path
from typing import Optional

import typer

from scopepilot.cli.app import app


class Ratio50(str, Enum):
    percentile = "percentile"
    mean = "mean"


@app.command(
    "params",
    help=(
        "Recommended ranges of the speed-law parameters (seed 001, Appendix G) for an image "
        "of WIDTH x HEIGHT px. With D = sqrt((W/2)^2 + (H/2)^2): "
        "ratio_0.02*D <= r <= ratio_0.5*D and r < R <= ratio_0.98*D, the ratios taken from "
        "the ratio row of a Table-I-like table: by default seed 001's Table I (shipped), "
        "cumulative case, 'Total' row (0.06, 0.38, 0.74). Also prints the advice on K "
        "(0 < K < 10, little effect) and V_max (above the fastest instrument tip; the seed "
        "bounds tip speed by 300 mm/s). Example: scopepilot params --width 1920 --height 1080"
    ),
)
def params(
    width: int = typer.Option(..., "--width", help="Image width in pixels (2*u0)."),
    height: int = typer.Option(..., "--height", help="Image height in pixels (2*v0)."),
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
    ratio_50: Ratio50 = typer.Option(
        Ratio50.percentile, "--ratio-50",
        help="Which statistic is ratio_0.5: the 50th percentile or the mean (the seed allows "
             "either; they differ for some rows)."),
    as_json: bool = typer.Option(False, "--json", help="Print the result as JSON."),
) -> None:
    from scopepilot.clinical.appendix_g import advice_text, recommend_parameters
    from scopepilot.clinical.table1 import TableError, load_table

    try:
        advice = recommend_parameters(load_table(table), width, height, case=case,
                                      instrument=instrument, ratio_50=ratio_50.value)
    except TableError as e:
        typer.echo(f"Error: {e}", err=True)
        raise typer.Exit(2) from None
    typer.echo(advice.model_dump_json(indent=2) if as_json else advice_text(advice))
