"""Command line: ``scopepilot <subcommand>``. Importing a module registers its subcommand."""

from scopepilot.cli.app import app
from scopepilot.cli import simulate as _simulate  # noqa: F401  (registers `simulate`)


def main() -> None:
    app()
