"""The one ``scopepilot`` typer application; each subcommand lives in its own module."""

import typer

app = typer.Typer(
    name="scopepilot",
    help=(
        "Autonomous laparoscope field-of-view control. A robot arm holds the scope "
        "under the trocar's remote centre of motion (RCM) and keeps the instrument "
        "tips in view. Start with `scopepilot simulate --help`."
    ),
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_show_locals=False,
)


@app.callback()
def _root() -> None:
    """Keeps subcommands as subcommands even while only one is registered."""
