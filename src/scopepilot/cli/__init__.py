"""Command line: ``scopepilot <subcommand>``. Importing a module registers its subcommand."""

from scopepilot.cli.app import app
from scopepilot.cli import params as _params  # noqa: F401
from scopepilot.cli import stats as _stats  # noqa: F401


def main() -> None:
    app()
