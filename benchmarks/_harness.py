"""Running a suite: context, timing (compile vs run), environment record, JSON, table."""

from __future__ import annotations

import datetime as _dt
import json
import math
import os
import platform
import subprocess
import sys
import time
import types
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["CompileClock", "Context", "environment", "run_suite", "format_table", "time_jitted"]


def environment() -> dict[str, Any]:
    """Versions, devices and machine facts recorded with every result."""
    import jax
    import jaxlib

    devices = jax.devices()
    try:
        commit = subprocess.run(
            ["git", "rev-parse", "HEAD"],
            capture_output=True,
            text=True,
            cwd=Path(__file__).resolve().parent,
            timeout=10,
        ).stdout.strip()
    except Exception:
        commit = ""
    return {
        "jax": jax.__version__,
        "jaxlib": jaxlib.__version__,
        "backend": jax.default_backend(),
        "device_kind": devices[0].device_kind,
        "device_count": len(devices),
        "cpu_count": os.cpu_count(),
        "python": platform.python_version(),
        "platform": platform.platform(),
        "git_commit": commit or "unknown",
        "date": _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds"),
    }


def _block(x):
    import jax

    return jax.block_until_ready(x)


def time_jitted(
    fn: Callable,
    *args,
    repeats: int = 3,
    min_time: float = 0.05,
    static_argnums: Sequence[int] = (),
) -> tuple[Any, dict[str, float]]:
    """Compiles `jax.jit(fn)` for `args`, then times the compiled call.

    Returns `(output, {"compile_s", "run_s", "runs"})` where `run_s` is the best
    mean over `repeats` rounds of at least `min_time` seconds each.
    """
    import jax

    t0 = time.perf_counter()
    compiled = jax.jit(fn, static_argnums=tuple(static_argnums)).lower(*args).compile()
    compile_s = time.perf_counter() - t0
    dyn = [a for i, a in enumerate(args) if i not in static_argnums]
    out = _block(compiled(*dyn))  # warm-up
    best, total_runs = math.inf, 0
    for _ in range(repeats):
        n, t0 = 0, time.perf_counter()
        while True:
            out = _block(compiled(*dyn))
            n += 1
            if time.perf_counter() - t0 >= min_time:
                break
        best = min(best, (time.perf_counter() - t0) / n)
        total_runs += n
    return out, {"compile_s": compile_s, "run_s": best, "runs": total_runs}


class Context:
    """What a suite gets: the mode, where to write, and helpers."""

    def __init__(self, name: str, *, quick: bool, out_dir: Path, verbose: bool = True,
                 settings: Mapping[str, Any] | None = None):
        self.name = name
        self.quick = quick
        self.settings = types.MappingProxyType(dict(settings or {}))  # resolved `--set` values
        self.out_dir = Path(out_dir)
        self.out_dir.mkdir(parents=True, exist_ok=True)
        self.verbose = verbose
        self.plots: list[str] = []
        self.time_jitted = time_jitted

    def log(self, msg: str) -> None:
        if self.verbose:
            print(f"  [{self.name}] {msg}", file=sys.stderr, flush=True)

    def savefig(self, fig, filename: str) -> Path:
        """Saves a matplotlib figure as `out_dir/<suite>_<filename>.png` and closes it."""
        import matplotlib.pyplot as plt

        stem = filename.removesuffix(".png")
        path = self.out_dir / f"{self.name}_{stem}.png"
        fig.savefig(path, dpi=120, bbox_inches="tight")
        plt.close(fig)
        self.plots.append(path.name)
        return path


def _jsonable(x: Any) -> Any:
    if isinstance(x, dict):
        return {str(k): _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    if isinstance(x, (np.generic,)):
        return x.item()
    if isinstance(x, np.ndarray):
        return x.tolist()
    if hasattr(x, "__array__") and not isinstance(x, (str, bytes)):
        return np.asarray(x).tolist()
    if isinstance(x, float) and not math.isfinite(x):
        return str(x)
    return x


def _cell(v: Any) -> str:
    if isinstance(v, (float, np.floating)):
        v = float(v)
        if v == 0 or not math.isfinite(v):
            return str(v)
        if abs(v) >= 1e5 or abs(v) < 1e-3:
            return f"{v:.3e}"
        return f"{v:.4g}"
    return str(v)


def format_table(rows: Sequence[dict[str, Any]]) -> str:
    """A plain fixed-width table (markdown-compatible) of row dicts."""
    if not rows:
        return "(no rows)"
    cols: list[str] = []
    for r in rows:
        cols += [c for c in r if c not in cols]
    cells = [[_cell(r.get(c, "")) for c in cols] for r in rows]
    widths = [max(len(c), *(len(row[i]) for row in cells)) for i, c in enumerate(cols)]

    def line(vals):
        return "| " + " | ".join(v.ljust(w) for v, w in zip(vals, widths, strict=True)) + " |"

    sep = "|" + "|".join("-" * (w + 2) for w in widths) + "|"
    return "\n".join([line(cols), sep, *(line(r) for r in cells)])


class CompileClock:
    """Seconds JAX spends tracing, lowering and compiling (or loading from the persistent
    cache) while entered, from `jax.monitoring`'s duration events."""

    EVENTS = {
        "/jax/core/compile/jaxpr_trace_duration": "trace_s",
        "/jax/core/compile/jaxpr_to_mlir_module_duration": "lower_s",
        "/jax/core/compile/backend_compile_duration": "compile_s",
    }

    def __init__(self):
        self.totals = dict.fromkeys(self.EVENTS.values(), 0.0)
        self.compiles = 0

    def __call__(self, event: str, duration: float, **_) -> None:
        name = self.EVENTS.get(event)
        if name is not None:
            self.totals[name] += duration
            self.compiles += name == "compile_s"

    def __enter__(self) -> CompileClock:
        import jax.monitoring

        jax.monitoring.register_event_duration_secs_listener(self)
        return self

    def __exit__(self, *exc) -> None:
        import jax.monitoring

        jax.monitoring.unregister_event_duration_listener(self)


def run_suite(suite, *, quick: bool, out_dir: Path, verbose: bool = True,
              overrides: Sequence[tuple[str, str]] = ()) -> dict[str, Any]:
    """Runs one suite, writes `out_dir/<suite>.json`, prints its table; returns the record.

    `overrides` are `(key, value text)` pairs from `--set`, checked against the suite's
    declared settings before anything runs.
    """
    from benchmarks._settings import resolve

    settings = resolve(suite.name, getattr(suite, "settings", {}), quick=quick,
                       overrides=overrides)
    ctx = Context(suite.name, quick=quick, out_dir=out_dir, verbose=verbose, settings=settings)
    t0, cpu0 = time.perf_counter(), time.process_time()
    with CompileClock() as clock:
        result = suite.fn(ctx) or {}
    wall, cpu = time.perf_counter() - t0, time.process_time() - cpu0
    unknown = set(result) - {"metrics", "table", "tables", "timings", "notes", "headline"}
    if unknown:
        raise ValueError(f"suite {suite.name!r} returned unknown keys {sorted(unknown)}.")
    record = {
        "suite": suite.name,
        "description": suite.description,
        "thesis": suite.thesis,
        "quick": quick,
        "settings": dict(settings),
        "wall_s": wall,
        # where the wall time went: CPU seconds of all threads, and JAX's compile pipeline
        "time": {"wall_s": wall, "cpu_s": cpu, **clock.totals, "compiles": clock.compiles},
        "metrics": result.get("metrics", {}),
        "table": result.get("table", []),
        "tables": result.get("tables", {}),
        "timings": result.get("timings", {}),
        "notes": result.get("notes", []),
        "headline": result.get("headline", []),
        "plots": ctx.plots,
        "environment": environment(),
    }
    path = Path(out_dir) / f"{suite.name}.json"
    path.write_text(json.dumps(_jsonable(record), indent=2) + "\n")
    env = record["environment"]
    print(
        f"\n## {suite.name} ({'quick' if quick else 'full'}; {env['device_kind']} x"
        f"{env['device_count']}, {env['cpu_count']} CPUs; {wall:.1f} s, of which compiling "
        f"{clock.totals['compile_s']:.1f} s; {cpu:.1f} CPU s)"
    )
    if record["table"]:
        print(format_table(record["table"]))
    for title, rows in record["tables"].items():
        print(f"\n### {title}")
        print(format_table(rows))
    for k, v in record["metrics"].items():
        print(f"  {k}: {_cell(v)}")
    for n in record["notes"]:
        print(f"  note: {n}")
    print(f"  -> {path}" + (f", plots: {', '.join(ctx.plots)}" if ctx.plots else ""))
    return record
