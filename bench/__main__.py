"""`make bench`: run every bench/bench_*.py and print its table.

Each module exposes ``main() -> None`` that prints a table of measured numbers, each with the
ratio against a named baseline measured in the same run. Nothing here is asserted in tests.

``python -m bench NAME... [--option ...]``: run the benchmarks whose names contain a NAME;
options after the names go to those benchmarks' ``main(argv)`` (e.g. ``python -m bench soak
--minutes 30`` for the full 30-minute memory soak).
"""

from __future__ import annotations

import importlib
import inspect
import pkgutil
import sys
import time
from pathlib import Path


def main(argv: list[str]) -> int:
    here = Path(__file__).parent
    names = sorted(m.name for m in pkgutil.iter_modules([str(here)]) if m.name.startswith("bench_"))
    first_opt = next((i for i, a in enumerate(argv) if a.startswith("-")), len(argv))
    wanted, options = argv[:first_opt], argv[first_opt:]
    if wanted:
        names = [n for n in names if any(a in n for a in wanted)]
        if not names:
            print(f"bench: no benchmark matches {' '.join(wanted)}; run python -m bench --help")
            return 2
    if not wanted and options and options[0] in ("-h", "--help"):
        # Help must not start every benchmark (some run for minutes).
        print(__doc__)
        for name in sorted(m.name for m in pkgutil.iter_modules([str(here)])
                           if m.name.startswith("bench_")):
            print(f"  {name[6:]:<22} {_summary(here / f'{name}.py')}")
        print("\npython -m bench NAME --help: that benchmark's options (where it has any)")
        return 0
    failed = 0
    for name in names:
        print(f"\n== {name} ==", flush=True)
        t0 = time.perf_counter()
        try:
            module = importlib.import_module(f"bench.{name}")
            if options and not inspect.signature(module.main).parameters:
                raise TypeError(f"{name} takes no options (given: {' '.join(options)})")
            if options:
                module.main(options)
            else:
                module.main()
        except Exception as exc:  # a broken benchmark must not hide the others
            failed += 1
            print(f"FAILED: {type(exc).__name__}: {exc}")
        print(f"({time.perf_counter() - t0:.1f} s)")
    return 1 if failed else 0


def _summary(path: Path) -> str:
    """The first line of a benchmark module's docstring, without importing it."""
    import ast
    doc = ast.get_docstring(ast.parse(path.read_text(encoding="utf-8"))) or ""
    return doc.strip().splitlines()[0] if doc.strip() else ""


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
