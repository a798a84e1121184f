"""pimachine-lfd: programs from tower-building demonstrations (thesis sec. 5.5.3, Fig. 43).

A 2D simulator: six unit cubes on a table; a person picks each cube of a build order and
places it on top of the previous one at a personal offset (about [0, 1.17]) with placement
noise. A = {pick(theta), place(theta)}, sequence mode, eq. 58. Each induced program is also
executed on a new scene with the same build order and offset (generalisation: every action
within e_max), which the thesis did not test.
"""

from __future__ import annotations

import time

import jax
import numpy as np

from benchmarks import Setting, register
from benchmarks.suites._pimachine_common import tower_demo
from jaxabs import pimachine as pm


@register("pimachine-lfd", cost=41, description="pi-machine: tower-building programs from "
          "demonstrations, with generalisation to new scenes", thesis="Fig. 43, sec. 5.5.3",
          settings={"demos": Setting(10, 300, "tower-building demonstrations")})
def run(ctx):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    n_demos = ctx.settings["demos"]
    rng = np.random.default_rng(0)
    spec = pm.Spec(actions={"pick": 2, "place": 2}, mode="sequence")
    rows = []
    example = None
    compile_s = 0.0
    t0 = time.perf_counter()
    for i in range(n_demos):
        trace, order, offset = tower_demo(rng)
        res = pm.induce(trace, spec, key=jax.random.key(i), max_iterations=100)
        compile_s += res.compile_seconds
        new, _, _ = tower_demo(rng, order=order, offset=offset)
        acts, th = pm.execute(res.program, new)
        e_max = spec.resolve_e_max(new)
        gen = bool(acts == new.actions and
                   np.all(np.linalg.norm(th - new.thetas, axis=-1) <= e_max))
        shared = [p for p in res.program.params() if p.name is not None]
        above = np.asarray(shared[0].value) if len(shared) == 1 else np.full(2, np.nan)
        rows.append(dict(solved=res.matched, generalises=gen, iterations=res.iterations,
                         seconds=res.seconds - res.compile_seconds, relational=len(shared) == 1,
                         above_err=float(np.linalg.norm(above - offset)), above=above,
                         offset=offset))
        if example is None and res.matched:
            example = (trace, res, order)
        if (i + 1) % 10 == 0:
            ctx.log(f"{i + 1}/{n_demos} demonstrations ({time.perf_counter() - t0:.0f} s)")
    solved = sum(r["solved"] for r in rows)
    gen = sum(r["generalises"] for r in rows)
    secs = np.array([r["seconds"] for r in rows])
    its = np.array([r["iterations"] for r in rows])
    aboves = np.array([r["above"] for r in rows if r["relational"]])
    table = [{
        "method": "pi-machine (ours)", "demos": n_demos, "solved": f"{solved}/{n_demos}",
        "generalises": f"{gen}/{n_demos}",
        "relational (shared 'above')": f"{sum(r['relational'] for r in rows)}/{n_demos}",
        "iterations_mean": float(its.mean()), "seconds_per_demo": float(secs.mean()),
        "seconds_per_iteration": float(secs.sum() / its.sum()),
        "above_param_mean": str(np.round(aboves.mean(0), 3)) if len(aboves) else "-",
        "above_err_median": float(np.median([r["above_err"] for r in rows])),
    }, {
        "method": "thesis (Clojure, i7)", "demos": 300, "solved": "300/300",
        "generalises": "not tested", "iterations_mean": 67.0, "seconds_per_demo": 67 * 0.4,
        "seconds_per_iteration": 0.4, "above_param_mean": "[-0.05 1.17]",
    }]
    if example is not None:
        trace, res, order = example
        fig, ax = plt.subplots(figsize=(7, 4.5))
        names = list(trace.variables)
        start = np.stack([trace.variables[n][0] for n in names])
        ax.scatter(start[:, 0], start[:, 1], marker="s", s=300, c="lightgray",
                   label="cubes at the start")
        th = trace.thetas
        for k, (a, t) in enumerate(zip(trace.actions, th, strict=True)):
            ax.scatter(*t, marker="v" if a == "pick" else "^",
                       c="tab:blue" if a == "pick" else "tab:red", s=40)
            ax.annotate(str(k), t, fontsize=7, xytext=(3, 3), textcoords="offset points")
        ax.set_title("demonstration (pick ▼, place ▲) and induced program", fontsize=9)
        ax.text(0.01, 0.99, "\n".join(_lines(res.program)), transform=ax.transAxes,
                fontsize=6.5, va="top", family="monospace")
        ax.set_aspect("equal")
        ax.set_ylim(-0.5, 8.5)
        ctx.savefig(fig, "fig43")
    fig, ax = plt.subplots(1, 2, figsize=(10, 3.5))
    ax[0].hist(its, bins=20)
    ax[0].set_xlabel("A* iterations per demonstration")
    ax[1].hist(secs, bins=20)
    ax[1].set_xlabel("seconds per demonstration (excl. compile)")
    ctx.savefig(fig, "iterations")
    metrics = {"solved_fraction": solved / n_demos, "generalises_fraction": gen / n_demos,
               "iterations_mean": float(its.mean()), "seconds_per_demo": float(secs.mean()),
               "compile_seconds": compile_s}
    notes = ["solved: the induced program matches the demonstration within e_max "
             "(5% of d_max) at every action, eq. 58; generalises: executed on a new scene "
             "with the same build order, every action within e_max.",
             "the relational program is reached by the abstraction pass after the first "
             "match (absolute placements -> (+ cube-loc p) with one shared p), kept because "
             "C(rho) is lower (eq. 56)."]
    return {"metrics": metrics, "table": table, "notes": notes}


def _lines(program):
    text = str(program.rounded(3))
    if text.startswith("(let"):
        head, _, body = text.partition("] (do ")
        return [head + "]"] + _split_do("(do " + body[:-1])
    return _split_do(text)


def _split_do(text):
    inner = text[len("(do "):-1]
    out, depth, cur = ["(do"], 0, ""
    for ch in inner:
        cur += ch
        depth += ch == "("
        depth -= ch == ")"
        if depth == 0 and cur.strip():
            out.append("  " + cur.strip())
            cur = ""
    out[-1] += ")"
    return out
