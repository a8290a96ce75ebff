"""Command line: ``scopepilot <subcommand>``. Importing a module registers its subcommand."""

from scopepilot.cli.app import app


def main() -> None:
    app()
