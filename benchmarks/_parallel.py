"""Running several suites at once, one process each (`python -m benchmarks quick --jobs N`).

Most suites keep one core busy (XLA compiles are single-threaded and their batches are
small), so on a 2-core machine two suites side by side take about the time of one. A suite
registered `exclusive=True` reports wall-clock measurements (throughput, speed ratios,
wall-budgeted searches); it runs while nothing else does, so a neighbour cannot skew them.

The rest start longest first (the duration recorded by the previous run in the output
folder, else the suite's `cost` hint), each in a child `python -m benchmarks SUITE` with the
same output folder, compile cache and settings. A child's progress lines (stderr, each
prefixed with its suite) stream as they come; its tables (stdout) are printed whole when it
ends, and kept in `OUT/logs/SUITE.log`.
"""

from __future__ import annotations

import json
import subprocess
import sys
import time
from collections.abc import Mapping, Sequence
from pathlib import Path

__all__ = ["run_parallel", "schedule"]


def _previous_wall(out_dir: Path, name: str) -> float | None:
    try:
        return float(json.loads((out_dir / f"{name}.json").read_text())["wall_s"])
    except (OSError, ValueError, KeyError, TypeError):
        return None


def schedule(suites: Mapping[str, object], out_dir: Path) -> tuple[list[str], list[str]]:
    """(exclusive suites, the others longest first) by last run's time, else `cost`."""
    def cost(name):
        wall = _previous_wall(out_dir, name)
        return wall if wall is not None else float(getattr(suites[name], "cost", 0.0))

    alone = [n for n, s in suites.items() if getattr(s, "exclusive", False)]
    shared = sorted((n for n in suites if n not in alone), key=cost, reverse=True)
    return alone, shared


def _command(name: str, *, quick: bool, out_dir: Path, compile_cache: str, quiet: bool,
             overrides: Sequence[tuple[str, str]], module: str | None = None) -> list[str]:
    cmd = [sys.executable, "-m", "benchmarks", name, "--out", str(out_dir),
           "--compile-cache", compile_cache]
    cmd += ["--suite-module", module] if module else []
    cmd += ["--quick"] if quick else []
    cmd += ["--quiet"] if quiet else []
    for key, value in overrides:
        cmd += ["--set", f"{key}={value}"]
    return cmd


def run_parallel(suites: Mapping[str, object], *, jobs: int, quick: bool, out_dir: Path,
                 compile_cache: str, quiet: bool,
                 overrides: Mapping[str, Sequence[tuple[str, str]]], command=None
                 ) -> tuple[list[dict], list[str]]:
    """Runs `suites` in up to `jobs` child processes; returns (records, failed names).

    `command(name, **options)` gives a child's argv (default: `python -m benchmarks NAME`
    with the options); each child must write `out_dir/NAME.json` and exit 0.
    """
    command = _command if command is None else command
    if not isinstance(jobs, int) or jobs < 1:
        raise ValueError(f"run_parallel: `jobs` must be an int >= 1, got {jobs!r}.")
    out_dir = Path(out_dir)
    logs = out_dir / "logs"
    logs.mkdir(parents=True, exist_ok=True)
    alone, shared = schedule(suites, out_dir)
    queue = [(n, True) for n in alone] + [(n, False) for n in shared]
    running: dict[str, tuple[subprocess.Popen, object, float]] = {}
    done: dict[str, int] = {}
    t_start = time.perf_counter()

    def start(name):
        log = (logs / f"{name}.log").open("w")
        cmd = command(name, quick=quick, out_dir=out_dir, compile_cache=compile_cache,
                       quiet=quiet, overrides=overrides.get(name, ()),
                       module=getattr(getattr(suites[name], "fn", None), "__module__", None))
        print(f"[{len(done) + len(running) + 1}/{len(suites)}] {name} "
              f"({'quick' if quick else 'full'}) ... elapsed "
              f"{time.perf_counter() - t_start:.0f} s", file=sys.stderr, flush=True)
        running[name] = (subprocess.Popen(cmd, stdout=log, stderr=None), log, time.perf_counter())

    def reap(block: bool):
        while running:
            for name, (proc, log, t0) in list(running.items()):
                if proc.poll() is not None:
                    log.close()
                    del running[name]
                    done[name] = proc.returncode
                    sys.stdout.write((logs / f"{name}.log").read_text())
                    sys.stdout.flush()
                    if proc.returncode:
                        print(f"  [{name}] FAILED (exit {proc.returncode}) after "
                              f"{time.perf_counter() - t0:.0f} s; log {logs / name}.log",
                              file=sys.stderr, flush=True)
                    return
            if not block:
                return
            time.sleep(0.2)

    try:
        while queue:
            name, exclusive = queue[0]
            if exclusive:
                while running:
                    reap(block=True)
            elif len(running) >= jobs:
                reap(block=True)
                continue
            queue.pop(0)
            start(name)
            if exclusive:
                reap(block=True)
        while running:
            reap(block=True)
    finally:
        for proc, log, _ in running.values():  # interrupted: stop the children too
            proc.terminate()
            log.close()
    records, failed = [], []
    for name in suites:
        if done.get(name) == 0:
            records.append(json.loads((out_dir / f"{name}.json").read_text()))
        else:
            failed.append(name)
    return records, failed
