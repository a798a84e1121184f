"""The README's results: one short table per method, generated from a results folder.

`python -m benchmarks readme [--out DIR]` reads the suite records in DIR (default `results/`)
and rewrites the part of README.md between `<!-- results:begin -->` and
`<!-- results:end -->`: for each method (the thesis's three, then the shared pieces) a table of
its suites' headline rows (`result | jaxabs | baseline / peers (same run) | thesis`), each
with the suite, mode, machine and date it came from. A suite without headline rows is listed
with its first metrics. Nothing outside the markers changes.
"""

from __future__ import annotations

import math
import re
from collections.abc import Sequence
from pathlib import Path

from benchmarks._harness import _cell
from benchmarks._report import load_records

__all__ = ["METHODS", "render", "update_readme"]

BEGIN, END = "<!-- results:begin -->", "<!-- results:end -->"

METHODS = (
    ("GLIDE (ch. 3)", ("glide",)),
    ("Perceptor gradients (ch. 4)", ("perceptor-zoo", "perceptor-cartpole",
                                     "perceptor-gridworld")),
    ("π-machine (ch. 5)", ("pimachine-physics", "pimachine-lfd", "pimachine-srbench",
                           "pimachine-throughput", "pimachine-dqn")),
    ("Shared pieces", ("infer", "bridge", "reliability")),
)
"""Which suites make each method's table, in order."""


def _esc(v) -> str:
    text = _cell(v) if isinstance(v, (int, float)) and not isinstance(v, bool) else str(v)
    return text.replace("|", "\\|").replace("\n", " ")


def _rows(record: dict) -> list[dict]:
    rows = list(record.get("headline", []))
    if rows:
        return rows
    metrics = [(k, v) for k, v in record.get("metrics", {}).items()
               if isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)]
    return [{"result": k, "jaxabs": v, "baseline": "", "thesis": ""} for k, v in metrics[:3]]


def render(records: Sequence[dict]) -> str:
    """The markdown between the markers."""
    by_name = {r["suite"]: r for r in records}
    out = []
    for title, names in METHODS:
        present = [by_name[n] for n in names if n in by_name]
        if not present:
            continue
        out += [f"**{title}**", "", "| suite | result | jaxabs | baseline / peers (same run) | "
                "thesis |", "|---|---|---|---|---|"]
        for r in present:
            for row in _rows(r):
                out.append(f"| `{r['suite']}` | " + " | ".join(
                    _esc(row.get(c, "")) for c in ("result", "jaxabs", "baseline", "thesis"))
                    + " |")
        envs = {(r["environment"].get("device_kind", "?"), r["environment"].get("cpu_count", "?"),
                 r["environment"].get("date", "?")[:10], "quick" if r.get("quick") else "full")
                for r in present if "environment" in r}
        out += ["", "<sub>" + "; ".join(f"{m} mode on {d} ({c} CPUs), {day}"
                                        for d, c, day, m in sorted(envs)) + "</sub>", ""]
    return "\n".join(out).rstrip() + "\n"


def update_readme(readme: Path, results: Path) -> str:
    """Rewrites the marked part of `readme` from the records in `results`; returns the text."""
    text = Path(readme).read_text()
    if text.count(BEGIN) != 1 or text.count(END) != 1 or text.index(BEGIN) > text.index(END):
        raise ValueError(f"readme: {readme} needs exactly one {BEGIN} ... {END} block.")
    records = load_records(results)
    if not records:
        raise ValueError(f"readme: no suite records in {results}; run `python -m benchmarks "
                         f"quick --out {results}` first.")
    new = re.sub(re.escape(BEGIN) + r".*?" + re.escape(END),
                 lambda _: BEGIN + "\n" + render(records) + END, text, flags=re.S)
    Path(readme).write_text(new)
    return new
