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

__all__ = ["HEADLINES", "METHODS", "render", "update_readme"]

BEGIN, END = "<!-- results:begin -->", "<!-- results:end -->"

METHODS = (
    ("GLIDE (ch. 3)", ("glide",)),
    ("Perceptor gradients (ch. 4)", ("perceptor-zoo", "perceptor-cartpole",
                                     "perceptor-gridworld")),
    ("π-machine (ch. 5)", ("pimachine-physics", "pimachine-lfd", "pimachine-srbench",
                           "pimachine-throughput", "pimachine-dqn")),
    ("Beyond the thesis: demonstrations -> program -> perceptor", ("loop",)),
    ("Shared pieces", ("infer", "bridge", "reliability")),
)
"""Which suites make each method's table, in order."""


def _esc(v) -> str:
    text = _cell(v) if isinstance(v, (int, float)) and not isinstance(v, bool) else str(v)
    return text.replace("|", "\\|").replace("\n", " ")


def _pct(v) -> str:
    return f"{100 * v:.0f}%"


HEADLINES = {
    "glide": [
        ("cubes localised within 10 cm (mixture model)",
         lambda m: _pct(m["cubes_within_10cm_mixture"]),
         lambda m: f"thesis IS {_pct(m['cubes_within_10cm_thesis_is'])}, exact DP "
                   f"{_pct(m['cubes_within_10cm_exact_dp'])}", "73% (human data)"),
        ("IS samples/s (thesis model); ESS with the DP proposal",
         lambda m: f"{m['is_samples_per_s']:.2g}; {m['is_dp_ess_fraction_median']:.2f} of N",
         lambda m: f"prior proposal ESS {m['is_ess_median']:.0f}", ""),
    ],
    "perceptor-zoo": [
        ("zoo tasks x seeds reaching 95% of the optimum greedily, without collapse (x 3 seeds; "
         "quick: 4 tasks, full: 8)",
         lambda m: _pct(m["default_success_fraction"]),
         lambda m: (f"thesis eq. 39-41: {_pct(m['thesis (eq. 39-41)_success_fraction'])}"
                    if "thesis (eq. 39-41)_success_fraction" in m else "thesis rule: full mode"),
         "—"),
        ("cost per iteration, default / previous default",
         lambda m: f"{m['default_over_previous_s_per_iteration']:.2f}×", lambda m: "", "—"),
        ("one piece out of the default (full mode): tasks x seeds succeeding",
         lambda m: _ablation(m), lambda m: "", "—"),
    ],
    "perceptor-cartpole": [
        ("return after the quick run (max 100; the true state in quick mode, pixels in "
         "full): perceptor / policy gradients / PPO",
         lambda m: f"{m['perceptor_final_return']:.1f}",
         lambda m: f"PG {m['policy_final_return']:.1f}, PPO {m['ppo_final_return']:.1f}",
         "perceptor 3000 it vs PG 7000 it to 195"),
        ("rendered env steps/s (twin, pure-JAX program)",
         lambda m: f"{m['steps_per_s_twin_jax']:.2g}",
         lambda m: f"host LQR costs {m['host_over_jax_cost_twin']:.2f}×", "—"),
    ],
    "perceptor-gridworld": [
        ("go to pose, greedy return after the quick run",
         lambda m: f"{m['eval_return[go_to_pose_autoencoding]']:.2f}",
         lambda m: f"optimum (A* on the true pose) {m['optimal_return_go_to_pose']:.2f}",
         "≈ 11.35 after 2000 it"),
    ],
    "pimachine-physics": [
        ("oscillator law exact at noise 0 / 1e-3 / 1e-2",
         lambda m: "/".join(_pct(m[f"exact_pi-machine_noise{n}"]) for n in ("0", "0.001", "0.01")),
         lambda m: "PySINDy " + "/".join(_pct(m[f"exact_PySINDy_noise{n}"])
                                         for n in ("0", "0.001", "0.01"))
                   + "; pyoperon " + "/".join(_pct(m[f"exact_pyoperon_noise{n}"])
                                              for n in ("0", "0.001", "0.01")),
         "found in 146 iterations"),
        ("iterations to the oscillator law", lambda m: f"{m['osc_iterations_mean_noise0']:.0f}",
         lambda m: "", "146"),
    ],
    "pimachine-lfd": [
        ("tower demonstrations solved / generalising to a new scene",
         lambda m: f"{_pct(m['solved_fraction'])} / {_pct(m['generalises_fraction'])}, "
                   f"{m['iterations_mean']:.0f} it", lambda m: "", "300/300, 67 it"),
    ],
    "pimachine-srbench": [
        ("exact recovery, quick slice (Feynman / Strogatz)",
         lambda m: f"{m['feynman_exact_pct']:.0f}% / {m['strogatz_exact_pct']:.0f}%",
         lambda m: ", ".join(f"{k} {v:.0f}%" for k, v in m["feynman_exact_pct_peers"].items()),
         "—"),
    ],
    "pimachine-throughput": [
        ("candidate-steps/s (forward + backward, T = 100), peak",
         lambda m: f"{m['peak_steps_per_s']:.2g} at B = {m['peak_batch']}",
         lambda m: f"{m['speedup_vs_kozax_at_peak']:.1f}× kozax", "~1e3"),
    ],
    "pimachine-dqn": [
        ("Pong score per game: DQN / induced program",
         lambda m: f"{m['dqn_score']:.1f} / {m['best_program_score']:.1f} "
                   f"(`{m['best_program']}`)",
         lambda m: f"ball tracker {m['tracker_score']:.1f}; random {m['random_score']:.1f}",
         "18.9 / 11.1 (Atari)"),
    ],
    "infer": [
        ("p(θ > 0.7 | 4 flips), exact 0.21030",
         lambda m: f"{m['many-flips_estimate']:.4f} ({m['many-flips_err_in_se']:.1f} se)",
         lambda m: f"{m['many-flips_speedup_vs_handrolled_default']:.0f}× NumPyro's default "
                   f"Predictive loop", "0.208"),
    ],
    "bridge": [
        ("host-program cost per rollout step, B = 1; host / pure JAX at B = 1024",
         lambda m: f"{m['overhead_us_per_step_B1']:.0f} µs; {m['host_over_pure_B1024']:.1f}×",
         lambda m: "pure-JAX program", "—"),
    ],
    "reliability": [
        ("hostile-input, fault, determinism and resume cases passing",
         lambda m: f"{m['passed']}/{m['cases']}", lambda m: "", "—"),
    ],
}
"""Per suite: (result, jaxabs(metrics), baseline(metrics), thesis) rows for its table."""


def _ablation(m: dict) -> str:
    """`- std floor 83%, ...` from the zoo's `<rule>_success_fraction` metrics of the rules
    that take one piece out of the default (KeyError when none ran)."""
    parts = [f"{k.removesuffix('_success_fraction')} {_pct(v)}" for k, v in m.items()
             if k.startswith(("- ", "+ ")) and k.endswith("_success_fraction")]
    if not parts:
        raise KeyError("ablation")
    return "; ".join(parts)


def _safe(fn, metrics) -> str:
    if not callable(fn):
        return str(fn)
    try:
        return fn(metrics)
    except (KeyError, TypeError, ValueError):
        return "—"


def _rows(record: dict) -> list[dict]:
    rows = list(record.get("headline", []))
    if rows:
        return rows
    m = record.get("metrics", {})
    if record.get("suite") in HEADLINES:
        # a headline whose metric this run did not measure (e.g. full mode only) is left out
        rows = [{"result": r, "jaxabs": _safe(j, m), "baseline": _safe(b, m),
                 "thesis": _safe(t, m)}
                for r, j, b, t in HEADLINES[record["suite"]]]
        return [r for r in rows if r["jaxabs"] != "—"] or rows[:1]
    metrics = [(k, v) for k, v in record.get("metrics", {}).items()
               if isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)]
    return [{"result": k, "jaxabs": v, "baseline": "", "thesis": ""} for k, v in metrics[:3]]


def render(records: Sequence[dict]) -> str:
    """The markdown between the markers."""
    by_name = {r["suite"]: r for r in records}
    listed = {n for _, names in METHODS for n in names}
    others = ("Other suites", tuple(sorted(n for n in by_name if n not in listed)))
    out = []
    for title, names in (*METHODS, others):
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
        out.append("")
        if envs:
            runs = sorted(tuple(map(str, e)) for e in envs)
            out += ["<sub>" + "; ".join(f"{m} mode on {d} ({c} CPUs), {day}"
                                        for d, c, day, m in runs) + "</sub>", ""]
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
