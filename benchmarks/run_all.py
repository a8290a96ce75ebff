"""``make bench``: runs every ``benchmarks/bench_*.py`` script's ``main()`` in turn."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path


def main() -> int:
    here = Path(__file__).parent
    failed = 0
    for script in sorted(here.glob("bench_*.py")):
        spec = importlib.util.spec_from_file_location(script.stem, script)
        module = importlib.util.module_from_spec(spec)
        try:
            spec.loader.exec_module(module)
            module.main()
        except Exception as exc:  # report and go on: one broken benchmark must not hide the others
            failed += 1
            print(f"{script.name}: FAILED: {type(exc).__name__}: {exc}", file=sys.stderr)
        print()
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
