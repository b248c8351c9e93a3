"""Run every benchmark module in turn: ``python -m benchmarks [name-substring ...]``."""

from __future__ import annotations

import importlib
import pkgutil
import sys

import benchmarks


def main(filters: list[str]) -> None:
    names = sorted(
        m.name for m in pkgutil.iter_modules(benchmarks.__path__) if m.name.startswith("bench_")
    )
    for name in names:
        if filters and not any(f in name for f in filters):
            continue
        print(f"\n=== {name} ===", flush=True)
        importlib.import_module(f"benchmarks.{name}").main()


if __name__ == "__main__":
    main(sys.argv[1:])
