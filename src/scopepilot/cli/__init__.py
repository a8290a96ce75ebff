"""Command line: ``scopepilot <subcommand>``. Importing a module registers its subcommand."""

from scopepilot.cli.app import app
from scopepilot.cli import simulate as _simulate  # noqa: F401  (registers `simulate`)
from scopepilot.cli import params as _params  # noqa: F401  (registers `params`)
from scopepilot.cli import stats as _stats  # noqa: F401  (registers `stats`)
from scopepilot.cli import compare as _compare  # noqa: F401  (registers `compare`)
from scopepilot.cli import dataset as _dataset  # noqa: F401  (registers `dataset render`)


def main() -> None:
    app()
