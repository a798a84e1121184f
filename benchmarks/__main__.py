"""Command line of the benchmark harness.

python -m benchmarks list                  the registered suites
python -m benchmarks report [--out DIR]    DIR/index.html from the suite records in DIR
python -m benchmarks readme [--out DIR]    README.md's results tables from the records in DIR
python -m benchmarks quick [--out DIR]     every suite in quick mode (the main job)
python -m benchmarks quick --jobs N        ... N suites at a time (default: one per core,
                                           up to 4, on a machine without an accelerator)
python -m benchmarks SUITE [--quick] [--out DIR] [--set key=value ...] [--seeds N]
python -m benchmarks SUITE --help          the suite's settings, their quick and full values

With several suites (quick / all), a setting is named `suite.key`.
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
        add_help=False,
        description="jaxabs benchmark harness: reproduces the thesis's results and runs peers "
        "side by side. Each run writes DIR/<suite>.json and PNG plots and prints a "
        "table.",
        epilog="suites: " + ", ".join(names) + ". 'quick' runs all of them in quick mode.",
    )
    p.add_argument("target", nargs="?",
                   help="'list', 'quick', 'all', 'report', 'readme' or a suite name")
    p.add_argument("--quick", action="store_true", help="small sizes (minutes on a 2-core CPU)")
    p.add_argument("--out", default="results", type=Path, help="output folder (default: results)")
    p.add_argument("--quiet", action="store_true", help="no progress lines")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", dest="assign",
                   help="a suite setting (repeatable; `suite.key=value` when several suites "
                   "run); `python -m benchmarks SUITE --help` lists a suite's settings")
    p.add_argument("--seeds", type=int, default=None, metavar="N",
                   help="shorthand for --set seeds=N (suites that declare a `seeds` setting)")
    p.add_argument("--compile-cache", default=str(Path.home() / ".cache" / "jaxabs" / "xla"),
                   metavar="DIR", help="JAX's persistent compilation cache, shared by suites and "
                   "runs (default: %(default)s; 'off' disables it)")
    p.add_argument("--jobs", default="auto", metavar="N",
                   help="quick / all: suites run at once, each in its own process ('auto': one "
                   "per CPU core up to 4 where JAX has no GPU/TPU plugin, else 1)")
    p.add_argument("-h", "--help", action="store_true", help="this help, or a suite's settings")
    return p


def _enable_compile_cache(path: Path) -> None:
    """Compiled programs persist in `path`, so a second run (or suite) skips their compiles."""
    import jax

    path.mkdir(parents=True, exist_ok=True)
    jax.config.update("jax_compilation_cache_dir", str(path))
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.5)
    jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)


def _jobs(value: str) -> int:
    """`--jobs`: a positive int, or 'auto' (cores up to 4; 1 beside an accelerator, which
    several processes would have to share)."""
    import importlib.util
    import os

    if value == "auto":
        accelerator = any(importlib.util.find_spec(m) is not None for m in
                          ("jax_cuda12_plugin", "jax_cuda13_plugin", "jax_rocm60_plugin",
                           "libtpu"))
        return 1 if accelerator else max(1, min(os.cpu_count() or 1, 4))
    try:
        jobs = int(value)
    except ValueError:
        jobs = 0
    if jobs < 1:
        raise ValueError(f"--jobs: expected a positive integer or 'auto', got {value!r}.")
    return jobs


def _overrides(args, names: list[str]) -> dict[str, list[tuple[str, str]]]:
    """`--set` / `--seeds` values per suite; a bare key needs exactly one suite."""
    from benchmarks._settings import parse_assignments

    items = parse_assignments(args.assign)
    if args.seeds is not None:
        items.append(("seeds", str(args.seeds)))
    per: dict[str, list[tuple[str, str]]] = {n: [] for n in names}
    for key, value in items:
        suite, dot, bare = key.partition(".")
        if dot and suite in per:
            per[suite].append((bare, value))
        elif dot:
            raise ValueError(f"--set {key}=...: no suite {suite!r} in this run "
                             f"({', '.join(names)}).")
        elif len(names) == 1:
            per[names[0]].append((key, value))
        else:
            raise ValueError(f"--set {key}=...: several suites run; name the setting as "
                             f"suite.{key}.")
    return per


def main(argv: list[str] | None = None) -> int:
    from benchmarks._harness import run_suite
    from benchmarks._registry import load, suites, unavailable

    argv = sys.argv[1:] if argv is None else list(argv)
    if "--suite-module" in argv[:-1]:  # a --jobs child: import its suite's module alone
        i = argv.index("--suite-module")
        all_suites, broken = load(argv[i + 1]), {}
        del argv[i:i + 2]
    else:
        all_suites, broken = suites(), unavailable()
    parser = _parser(list(all_suites))
    args = parser.parse_args(argv)
    if args.help:
        if args.target in all_suites:
            from benchmarks._settings import describe

            print(describe(args.target, all_suites[args.target].settings))
        else:
            parser.print_help()
        return 0
    if args.target is None:
        parser.print_usage(sys.stderr)
        print("error: name a target: list, quick, all or a suite", file=sys.stderr)
        return 2
    if args.target == "list":
        for s in all_suites.values():
            thesis = f"  [{s.thesis}]" if s.thesis else ""
            print(f"{s.name:24s} {s.description}{thesis}")
        for mod, err in broken.items():
            print(f"{'(' + mod + ')':24s} unavailable: {err}")
        return 0
    if args.target == "report":
        from benchmarks._report import write_report

        print(f"report: {write_report(args.out)}")
        return 0
    if args.target == "readme":
        from benchmarks._readme import update_readme

        readme = Path(__file__).resolve().parents[1] / "README.md"
        update_readme(readme, args.out)
        print(f"readme: results tables in {readme} rewritten from {args.out}/")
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
    try:
        jobs = _jobs(args.jobs) if args.target in ("quick", "all") else 1
        per_suite = _overrides(args, names)
        from benchmarks._settings import resolve

        for name in names:  # every setting checked before any suite runs
            resolve(name, all_suites[name].settings, quick=quick, overrides=per_suite[name])
    except (ValueError, TypeError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    failed, records, t_start = [], [], time.perf_counter()
    if args.target in ("quick", "all"):
        failed += [f"{mod} (import failed)" for mod in broken]
    if jobs > 1:
        from benchmarks._parallel import run_parallel

        records, failed_runs = run_parallel(
            {n: all_suites[n] for n in names}, jobs=jobs, quick=quick, out_dir=args.out,
            compile_cache=args.compile_cache, quiet=args.quiet, overrides=per_suite)
        failed += failed_runs
        names = []  # ran
    elif args.compile_cache != "off":
        _enable_compile_cache(Path(args.compile_cache))
    for i, name in enumerate(names, 1):
        if len(names) > 1:  # (a single suite, e.g. a --jobs child, needs no counter)
            print(f"[{i}/{len(names)}] {name} ({'quick' if quick else 'full'}) ... "
                  f"elapsed {time.perf_counter() - t_start:.0f} s", file=sys.stderr, flush=True)
        try:
            records.append(run_suite(all_suites[name], quick=quick, out_dir=args.out,
                                     verbose=not args.quiet, overrides=per_suite[name]))
        except Exception:
            traceback.print_exc()
            failed.append(name)
    total = time.perf_counter() - t_start
    if args.target in ("quick", "all"):
        from benchmarks._report import write_report

        print(f"report: {write_report(args.out, records, failed=failed, total_s=total, jobs=jobs)}")
    print(
        f"\n{len(records)}/{len(records) + len(failed)} suites done in {total:.1f} s"
        f"{f' ({jobs} at a time)' if jobs > 1 else ''}; results in "
        f"{args.out}/" + (f"; FAILED: {', '.join(failed)}" if failed else "")
    )
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
