"""Before/after table of two results folders: `python -m benchmarks.compare BEFORE AFTER`.

For every suite present in either folder, every numeric metric side by side with the change
(relative where both are non-zero). Wall times are listed separately: they are not metrics.
Used to show that a refactor left every suite's quick-mode metrics unchanged (same machine, one
run right after the other).
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

from benchmarks._harness import _cell, format_table
from benchmarks._report import load_records

__all__ = ["compare", "main"]


def _num(v):
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def _flat(record: dict) -> dict:
    """The numbers of a record: its metrics, and each table cell as `table/<row label>/<col>`.

    A row's label is its first column's value (its first two when the first repeats), so
    rows match across runs by what they are, not by position.
    """
    out = dict(record.get("metrics", {}))
    tables = {"table": record.get("table", []), **record.get("tables", {})}
    for title, rows in tables.items():
        firsts = [str(next(iter(r.values()), "")) for r in rows]
        for i, r in enumerate(rows):
            vals = list(r.values())
            label = firsts[i] if firsts.count(firsts[i]) == 1 or len(vals) < 2 else \
                f"{firsts[i]}, {vals[1]}"
            for col, v in list(r.items())[1:]:
                if _num(v):
                    out[f"{title}/{label}/{col}"] = v
    return out


def _short(v) -> str:
    return "-" if v is None else _cell(v)[:40]


def compare(before: Path, after: Path, *, rtol: float = 0.0) -> list[dict]:
    """Rows `{suite, metric, before, after, change}`; `rtol` hides changes within it."""
    a = {r["suite"]: r for r in load_records(before)}
    b = {r["suite"]: r for r in load_records(after)}
    rows = []
    for suite in sorted(set(a) | set(b)):
        ma, mb = _flat(a.get(suite, {})), _flat(b.get(suite, {}))
        for key in list(ma) + [k for k in mb if k not in ma]:
            va, vb = ma.get(key), mb.get(key)
            if _num(va) and _num(vb):
                change = (vb - va) / abs(va) if va else (0.0 if vb == 0 else math.inf)
                if rtol > 0 and abs(change) <= rtol:
                    continue
                ch = f"{change:+.1%}" if math.isfinite(change) else "new"
            else:
                ch = "same" if va == vb else "changed"
                if ch == "same" and rtol > 0:
                    continue
            rows.append({"suite": suite, "metric": key[:90], "before": _short(va),
                         "after": _short(vb), "change": ch})
        rows.append({"suite": suite, "metric": "(wall s)",
                     "before": _cell(a.get(suite, {}).get("wall_s", "-")),
                     "after": _cell(b.get(suite, {}).get("wall_s", "-")), "change": ""})
    return rows


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m benchmarks.compare", description=__doc__)
    p.add_argument("before", type=Path)
    p.add_argument("after", type=Path)
    p.add_argument("--rtol", type=float, default=0.0,
                   help="hide metrics whose relative change is within this (default: show all)")
    args = p.parse_args(argv)
    for d in (args.before, args.after):
        if not d.is_dir():
            print(f"error: {d} is not a results folder", file=sys.stderr)
            return 2
    print(format_table(compare(args.before, args.after, rtol=args.rtol)))
    return 0


if __name__ == "__main__":
    sys.exit(main())
