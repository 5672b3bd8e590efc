"""`make bench`: run every benchmark module's main() in turn and print its results.

Each benchmarks/bench_<area>.py exposes ``main(argv: list[str] | None = None) -> int`` and
writes its own results file (benchmarks/results_<area>.md); benchmarks/README.md gathers them.
"""

from __future__ import annotations

import importlib
import pkgutil
import sys
import time
from pathlib import Path


def main() -> int:
    """Run all benchmarks; a failing one is reported and the others still run."""
    here = Path(__file__).resolve().parent
    names = sorted(m.name for m in pkgutil.iter_modules([str(here)]) if m.name.startswith("bench_"))
    only = sys.argv[1:]
    failures = 0
    for name in names:
        if only and name not in only:
            continue
        print(f"\n=== {name} ===", flush=True)
        started = time.perf_counter()
        module = importlib.import_module(f"benchmarks.{name}")
        try:
            code = module.main([])
        except Exception as err:
            print(f"{name} failed: {err!r}")
            code = 1
        failures += int(code != 0)
        print(f"=== {name}: {time.perf_counter() - started:.1f} s ===", flush=True)
    return 1 if failures else 0


if __name__ == "__main__":
    sys.exit(main())
