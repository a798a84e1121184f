"""Command line of the benchmark harness.

python -m benchmarks list                  the registered suites
python -m benchmarks quick [--out DIR]     every suite in quick mode (the main job)
python -m benchmarks SUITE [--quick] [--out DIR]
"""

from __future__ import annotations

import argparse
import sys
import time
import traceback
from pathlib import Path


def _parser(names: list[str]) -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="python -m benchmarks",
        description="jaxabs benchmark harness: reproduces the thesis's results and runs peers "
        "side by side. Each run writes DIR/<suite>.json and PNG plots and prints a "
        "table.",
        epilog="suites: " + ", ".join(names) + ". 'quick' runs all of them in quick mode.",
    )
    p.add_argument("target", help="'list', 'quick', 'all' or a suite name")
    p.add_argument("--quick", action="store_true", help="small sizes (minutes on a 2-core CPU)")
    p.add_argument("--out", default="results", type=Path, help="output folder (default: results)")
    p.add_argument("--quiet", action="store_true", help="no progress lines")
    return p


def main(argv: list[str] | None = None) -> int:
    from benchmarks._harness import run_suite
    from benchmarks._registry import suites, unavailable

    all_suites = suites()
    broken = unavailable()
    args = _parser(list(all_suites)).parse_args(argv)
    if args.target == "list":
        for s in all_suites.values():
            thesis = f"  [{s.thesis}]" if s.thesis else ""
            print(f"{s.name:24s} {s.description}{thesis}")
        for mod, err in broken.items():
            print(f"{'(' + mod + ')':24s} unavailable: {err}")
        return 0
    if args.target in ("quick", "all"):
        names, quick = list(all_suites), args.target == "quick" or args.quick
    elif args.target in all_suites:
        names, quick = [args.target], args.quick
    else:
        print(
            f"error: unknown suite {args.target!r}; known: {', '.join(all_suites)} "
            f"(or list / quick / all)",
            file=sys.stderr,
        )
        return 2
    failed, t_start = [], time.perf_counter()
    if args.target in ("quick", "all"):
        failed += [f"{mod} (import failed)" for mod in broken]
    for i, name in enumerate(names, 1):
        print(
            f"[{i}/{len(names)}] {name} ({'quick' if quick else 'full'}) ... "
            f"elapsed {time.perf_counter() - t_start:.0f} s",
            file=sys.stderr,
            flush=True,
        )
        try:
            run_suite(all_suites[name], quick=quick, out_dir=args.out, verbose=not args.quiet)
        except Exception:
            traceback.print_exc()
            failed.append(name)
    total = time.perf_counter() - t_start
    print(
        f"\n{len(names) - len(failed)}/{len(names)} suites done in {total:.1f} s; results in "
        f"{args.out}/" + (f"; FAILED: {', '.join(failed)}" if failed else "")
    )
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
