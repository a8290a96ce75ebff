"""Command line: ``scopepilot <subcommand>``. Importing a module registers its subcommand."""

from scopepilot.cli.app import app
from scopepilot.cli import detect_eval, track, train  # noqa: F401  (register subcommands)


def main() -> None:
    app()
