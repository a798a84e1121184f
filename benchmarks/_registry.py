"""The suite registry: each suite module in `benchmarks/suites/` registers itself."""

from __future__ import annotations

import contextlib
import importlib
import pkgutil
import sys
import types
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

from benchmarks._settings import Setting

__all__ = ["Suite", "get", "load", "register", "suites", "unavailable"]


@dataclass(frozen=True)
class Suite:
    name: str
    fn: Callable[[Any], dict]
    description: str
    thesis: str = ""  # the thesis figure/table it reproduces
    settings: Mapping[str, Setting] = field(default_factory=dict)  # `--set key=value`
    exclusive: bool = False  # its results are wall-clock measurements: it runs alone
    cost: float = 0.0  # rough quick-mode seconds, to start long suites first (a hint only)


_SUITES: dict[str, Suite] = {}
_DISCOVERED = False
_BROKEN: dict[str, str] = {}  # suite module -> import error


def register(name: str, *, description: str, thesis: str = "",
             settings: Mapping[str, Setting] | None = None, exclusive: bool = False,
             cost: float = 0.0):
    """Decorator: `@register("bridge", description=...)` on `def run(ctx) -> dict`.

    `settings` declares the suite's settings (name -> `Setting(quick, full, help)`); a run
    gets them resolved as `ctx.settings` (see `benchmarks._settings`).

    The function returns a dict with any of: `metrics` (name -> number),
    `table` (list of row dicts, printed and saved), `tables` (title -> list of
    row dicts, for suites with several tables), `timings` (name ->
    {"compile_s", "run_s", ...}), `notes` (list of strings), `headline` (a few rows
    `{"result", "jaxabs", "baseline", "thesis"}` for the README's results table; see
    `benchmarks._readme`).
    """

    def deco(fn):
        if name in _SUITES and _SUITES[name].fn is not fn:
            raise ValueError(f"benchmark suite {name!r} is registered twice.")
        for key, s in (settings or {}).items():
            if not isinstance(s, Setting) or not key.isidentifier():
                raise TypeError(f"benchmark suite {name!r}: setting {key!r} must be an "
                                f"identifier mapped to a Setting, got {s!r}.")
        _SUITES[name] = Suite(name, fn, description, thesis,
                              types.MappingProxyType(dict(settings or {})), bool(exclusive),
                              float(cost))
        return fn

    return deco


def _discover() -> None:
    global _DISCOVERED
    if _DISCOVERED:
        return
    pkg = importlib.import_module("benchmarks.suites")

    # Some dependencies print at import time (mujoco.mjx: "Failed to import warp"); keep
    # stdout for the harness's own output and send such chatter to stderr.
    with contextlib.redirect_stdout(sys.stderr):
        for mod in sorted(pkgutil.iter_modules(pkg.__path__), key=lambda m: m.name):
            if mod.name.startswith("_"):
                continue
            try:
                importlib.import_module(f"{pkg.__name__}.{mod.name}")
            except ImportError as e:  # e.g. brax missing: the other suites still run
                _BROKEN[mod.name] = f"{type(e).__name__}: {e}"
                print(f"benchmarks: suite module {mod.name!r} is unavailable: {e}", file=sys.stderr)
    _DISCOVERED = True


def load(module: str) -> dict[str, Suite]:
    """The suites registered after importing only `module` (a `--jobs` child's fast start:
    the other suites' imports, brax and mujoco among them, are skipped)."""
    with contextlib.redirect_stdout(sys.stderr):
        importlib.import_module(module)
    return dict(sorted(_SUITES.items()))


def suites() -> dict[str, Suite]:
    """All registered suites, by name (imports `benchmarks/suites/*.py`)."""
    _discover()
    return dict(sorted(_SUITES.items()))


def unavailable() -> dict[str, str]:
    """Suite modules that failed to import (module name -> error)."""
    _discover()
    return dict(_BROKEN)


def get(name: str) -> Suite:
    all_suites = suites()
    if name not in all_suites:
        raise KeyError(f"unknown benchmark suite {name!r}; known: {', '.join(all_suites)}")
    return all_suites[name]
