"""One self-contained HTML report of a results folder: `results/index.html`.

Every suite's record (`<suite>.json`) becomes a section: what it reproduces (the thesis's
figure or table), its wall time and settings, its tables, metrics and notes, and its PNG
plots embedded as data URIs, so the file opens offline and can be mailed as it is. The
header gives the environment (device, versions, commit) and a table of the time per suite.
"""

from __future__ import annotations

import base64
import html
import json
from collections.abc import Sequence
from pathlib import Path

from benchmarks._harness import _cell

__all__ = ["write_report", "load_records"]

_STYLE = """
body{font-family:system-ui,sans-serif;max-width:1100px;margin:2em auto;padding:0 1em;color:#222}
h1{font-size:1.6em} h2{border-bottom:1px solid #ccc;padding-bottom:.2em;margin-top:2em}
table{border-collapse:collapse;margin:.6em 0;font-size:.85em}
td,th{border:1px solid #ddd;padding:.2em .5em;text-align:right} th{background:#f3f3f3}
td:first-child,th:first-child,td.t{text-align:left} .meta{color:#555;font-size:.9em}
img{max-width:100%;border:1px solid #eee;margin:.4em 0} .fail{color:#b00}
"""


def _table(rows: Sequence[dict]) -> str:
    if not rows:
        return ""
    cols: list[str] = []
    for r in rows:
        cols += [c for c in r if c not in cols]
    head = "".join(f"<th>{html.escape(str(c))}</th>" for c in cols)
    def td(v):
        text = html.escape(_cell(v))
        return f"<td>{text}</td>" if isinstance(v, (int, float)) else f"<td class='t'>{text}</td>"

    body = "".join("<tr>" + "".join(td(r.get(c, "")) for c in cols) + "</tr>" for r in rows)
    return f"<table><tr>{head}</tr>{body}</table>"


def _image(path: Path) -> str:
    if not path.is_file():
        return f'<p class="fail">missing plot {html.escape(path.name)}</p>'
    data = base64.b64encode(path.read_bytes()).decode("ascii")
    return f'<img alt="{html.escape(path.name)}" src="data:image/png;base64,{data}">'


def load_records(out_dir: Path) -> list[dict]:
    """The suite records (`*.json` with a `suite` key) in `out_dir`, by suite name."""
    records = []
    for p in sorted(Path(out_dir).glob("*.json")):
        try:
            rec = json.loads(p.read_text())
        except (OSError, json.JSONDecodeError) as e:
            raise ValueError(f"report: cannot read the suite record {p}: {e}") from e
        if isinstance(rec, dict) and "suite" in rec:
            records.append(rec)
    return records


def write_report(out_dir: Path, records: Sequence[dict] | None = None, *,
                 failed: Sequence[str] = (), total_s: float | None = None,
                 jobs: int = 1) -> Path:
    """Writes `out_dir/index.html` from `records` (default: every record in `out_dir`).

    `total_s` is the whole run's wall time, with `jobs` suites run at a time."""
    out_dir = Path(out_dir)
    records = load_records(out_dir) if records is None else list(records)
    env = records[0]["environment"] if records else {}
    parts = [f"<!doctype html><html><head><meta charset='utf-8'><title>jaxabs results</title>"
             f"<style>{_STYLE}</style></head><body><h1>jaxabs benchmark results</h1>"]
    if env:
        parts.append('<p class="meta">' + html.escape(
            f"{env.get('device_kind')} x{env.get('device_count')} ({env.get('backend')}), "
            f"{env.get('cpu_count')} CPUs; jax {env.get('jax')}, python {env.get('python')}; "
            f"commit {env.get('git_commit')}; {env.get('date')}") + "</p>")
    def clock(r):  # where a suite's time went (records from before 2026-12-18 lack it)
        t = r.get("time", {})
        return {"CPU s": t.get("cpu_s", ""), "compile s": t.get("compile_s", ""),
                "compiles": t.get("compiles", "")}

    summary = [{"suite": r["suite"], "mode": "quick" if r.get("quick") else "full",
                "thesis": r.get("thesis", ""), "wall s": r.get("wall_s"), **clock(r)}
               for r in records]
    if total_s is not None:
        summary.append({"suite": f"total ({jobs} at a time)" if jobs > 1 else "total",
                        "mode": "", "thesis": "", "wall s": total_s})
    parts.append("<h2>Suites</h2>" + _table(summary))
    if failed:
        parts.append('<p class="fail">failed: ' + html.escape(", ".join(failed)) + "</p>")
    for r in records:
        parts.append(f"<h2 id='{html.escape(r['suite'])}'>{html.escape(r['suite'])}</h2>")
        parts.append(f"<p>{html.escape(r.get('description', ''))}</p>")
        meta = f"thesis: {r.get('thesis') or '-'}; {r.get('wall_s', 0):.1f} s"
        if r.get("settings"):
            meta += "; settings: " + ", ".join(f"{k}={v}" for k, v in r["settings"].items())
        parts.append(f'<p class="meta">{html.escape(meta)}</p>')
        parts.append(_table(r.get("table", [])))
        for title, rows in r.get("tables", {}).items():
            parts.append(f"<h3>{html.escape(title)}</h3>" + _table(rows))
        if r.get("metrics"):
            parts.append(_table([{"metric": k, "value": v} for k, v in r["metrics"].items()]))
        for n in r.get("notes", []):
            parts.append(f"<p class='meta'>note: {html.escape(str(n))}</p>")
        parts.extend(_image(out_dir / name) for name in r.get("plots", []))
    parts.append("</body></html>")
    path = out_dir / "index.html"
    path.write_text("\n".join(parts))
    return path
