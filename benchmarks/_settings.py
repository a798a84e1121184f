"""Suite settings: declared per suite, given on the command line as `--set key=value`.

A suite declares its settings when it registers (`settings={"budget": Setting(20.0, 60.0,
"seconds per problem")}`): a quick-mode and a full-mode default and one line of help. The
harness resolves them for a run (`resolve`): defaults of the mode, then the user's
`--set` values parsed to the default's type. An unknown key, a value of the wrong type or
an empty value is an error that names the suite and the key; nothing is read from
environment variables. The resolved values are `ctx.settings` and are recorded in the
suite's JSON.
"""

from __future__ import annotations

import dataclasses
import math
import types
from collections.abc import Mapping, Sequence
from typing import Any

__all__ = ["Setting", "parse_assignments", "resolve", "describe"]

_TRUE, _FALSE = {"1", "true", "yes", "on"}, {"0", "false", "no", "off"}


@dataclasses.dataclass(frozen=True)
class Setting:
    """One setting of a suite: its quick and full defaults (same type) and a help line."""

    quick: bool | int | float | str
    full: bool | int | float | str
    help: str = ""

    def __post_init__(self):
        kinds = {type(self.quick), type(self.full)}
        if len(kinds) != 1 or not kinds <= {bool, int, float, str}:
            raise TypeError(f"Setting: quick and full defaults must be one of bool, int, float, "
                            f"str and of the same type, got {self.quick!r} and {self.full!r}.")

    def default(self, quick: bool):
        return self.quick if quick else self.full


def _parse(suite: str, key: str, text: str, kind: type):
    where = f"benchmark suite {suite!r}: setting {key!r}"
    if not isinstance(text, str):
        raise TypeError(f"{where} must be given as text, got {type(text).__name__}.")
    if text.strip() == "":
        raise ValueError(f"{where} is empty.")
    if kind is bool:
        low = text.strip().lower()
        if low in _TRUE | _FALSE:
            return low in _TRUE
        raise ValueError(f"{where} expects true/false, got {text!r}.")
    if kind is int:
        try:
            return int(text, 10)
        except ValueError:
            raise ValueError(f"{where} expects an integer, got {text!r}.") from None
    if kind is float:
        try:
            v = float(text)
        except ValueError:
            raise ValueError(f"{where} expects a number, got {text!r}.") from None
        if not math.isfinite(v):
            raise ValueError(f"{where} expects a finite number, got {text!r}.")
        return v
    return text


def parse_assignments(items: Sequence[str]) -> list[tuple[str, str]]:
    """`["a=1", "suite.b=x"]` -> `[("a", "1"), ("suite.b", "x")]`; refuses items without `=`."""
    out = []
    for item in items:
        key, sep, value = item.partition("=")
        if not sep or not key.strip():
            raise ValueError(f"--set expects key=value, got {item!r}.")
        out.append((key.strip(), value))
    return out


def resolve(suite: str, declared: Mapping[str, Setting], *, quick: bool,
            overrides: Sequence[tuple[str, str]] = ()) -> Mapping[str, Any]:
    """The settings of one run of `suite`: mode defaults, then the overrides (parsed, typed).

    Raises:
      ValueError: an override names a key the suite does not declare, or has a bad value.
    """
    values = {k: s.default(quick) for k, s in declared.items()}
    for key, text in overrides:
        if key not in declared:
            known = ", ".join(sorted(declared)) or "none"
            raise ValueError(f"benchmark suite {suite!r} has no setting {key!r} "
                             f"(its settings: {known}; see `python -m benchmarks {suite} --help`).")
        values[key] = _parse(suite, key, text, type(declared[key].quick))
    return types.MappingProxyType(values)


def describe(suite: str, declared: Mapping[str, Setting]) -> str:
    """The `python -m benchmarks SUITE --help` text: each setting, its type, quick and full."""
    if not declared:
        return f"suite {suite!r} declares no settings."
    rows = [("setting", "type", "quick", "full", "")]
    rows += [(k, type(s.quick).__name__, repr(s.quick), repr(s.full), s.help)
             for k, s in sorted(declared.items())]
    widths = [max(len(r[i]) for r in rows) for i in range(4)]
    lines = [f"settings of {suite!r} (python -m benchmarks {suite} [--quick] --set key=value ...):"]
    for r in rows:
        lines.append("  " + "  ".join(c.ljust(w) for c, w in zip(r[:4], widths, strict=True))
                     + ("  " + r[4] if r[4] else ""))
    return "\n".join(lines)
