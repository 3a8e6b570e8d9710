"""Run the benchmarks: `python -m bench` runs all, `python -m bench perception planning` a selection."""

from __future__ import annotations

import importlib
import sys

MODULES = ("synthetic", "perception", "planning", "engine", "thesis", "recording", "control_loop", "soak", "live", "sweep",
           "smoothing", "hands")


def main(argv: list[str]) -> int:
    """Run the named benchmark modules (all when none is named)."""
    names = argv or list(MODULES)
    unknown = [n for n in names if n not in MODULES]
    if unknown:
        print(f"unknown benchmark(s) {', '.join(unknown)}; choose from {', '.join(MODULES)}", file=sys.stderr)
        return 2
    for name in names:
        try:
            module = importlib.import_module(f"bench.{name}")
        except ModuleNotFoundError as exc:
            if exc.name == f"bench.{name}":
                print(f"[bench] {name}: not present yet, skipped")
                continue
            raise
        print(f"\n===== bench.{name} =====")
        module.main()
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
