"""pimachine-physics: inducing laws of motion (thesis sec. 5.5.1, Fig. 41) with peers.

Damped linear oscillators x'' = k1 x + k2 x' (random k1, k2) and a pendulum, 1 s at 100 Hz,
A = {accel(theta)}, noise 0, 1e-3 and 1e-2 of each signal's RMS. Peers on the same traces:
PySINDy (STLSQ on a degree-2 polynomial library of (x, v)), pyoperon and gplearn
(SymbolicRegressor with add/sub/mul). Exact recovery: the model as a sympy expression,
expanded, coefficients rounded to 3 significant figures of the largest one (numerical dust
below that vanishes), must have exactly the true monomials {x, v} with coefficients within 5%.
"""

from __future__ import annotations

import math
import time
import warnings

import jax
import numpy as np
import sympy

from benchmarks import Setting, register
from benchmarks.suites._pimachine_common import simulate_oscillator, simulate_pendulum
from jaxabs import pimachine as pm

X, V = sympy.symbols("x v")


def _program_sympy(prog: pm.Program):
    def go(n):
        if isinstance(n, pm.Var):
            return {"x": X, "v": V}[n.name]
        if isinstance(n, pm.Param):
            return sympy.Float(n.value[0])
        a, b = (go(c) for c in n.args)
        return {"+": a + b, "-": a - b, "*": a * b}[n.fn]
    return go(prog.root.arg)


def _exactness(expr, k1, k2):
    """(exact, relative coefficient error, size) of a sympy model of x''."""
    poly = sympy.Poly(sympy.expand(expr), X, V)
    terms = {m: float(c) for m, c in poly.terms()}
    scale = max((abs(float(c)) for c in terms.values()), default=0.0)
    kept = {}
    for mono, c in terms.items():
        c = float(c)
        if scale > 0 and abs(c) >= 0.5e-3 * scale:  # 3 significant figures of the largest
            kept[mono] = float(f"{c:.3g}")
    truth = {(1, 0): k1, (0, 1): k2}
    truth = {m: c for m, c in truth.items() if c != 0}
    err = max(abs(terms.get(m, 0.0) - c) / abs(c) for m, c in truth.items())
    exact = bool(set(kept) == set(truth) and err < 0.05)
    return exact, float(err)


def _sindy(X_in, acc):
    import pysindy as ps
    m = ps.SINDy(feature_library=ps.PolynomialLibrary(degree=2), optimizer=ps.STLSQ(
        threshold=0.05))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        m.fit(X_in, t=0.01, x_dot=np.c_[X_in[:, 1], acc], feature_names=["x", "v"])
    coef = m.coefficients()[1]
    feats = [1, X, V, X ** 2, X * V, V ** 2]
    expr = sum(sympy.Float(c) * f for c, f in zip(coef, feats, strict=True) if c != 0)
    size = 2 * int(np.count_nonzero(coef)) - 1 + sum(
        1 for c, f in zip(coef, feats, strict=True) if c != 0 and f != 1)
    return expr, lambda Z: m.predict(Z)[:, 1], size


def _operon(X_in, acc, seed):
    from pyoperon.sklearn import SymbolicRegressor
    r = SymbolicRegressor(allowed_symbols="add,sub,mul,constant,variable", generations=50,
                          population_size=500, max_length=20, random_state=seed, n_threads=1)
    r.fit(X_in, acc)
    text = r.get_model_string(r.model_, 6, ["x", "v"])
    expr = sympy.sympify(text, locals={"x": X, "v": V})
    return expr, r.predict, int(r.model_.Length)


def _gplearn(X_in, acc, seed, quick):
    from gplearn.genetic import SymbolicRegressor
    g = SymbolicRegressor(population_size=300 if quick else 1000,
                          generations=5 if quick else 20,
                          function_set=("add", "sub", "mul"), parsimony_coefficient=0.001,
                          random_state=seed, n_jobs=1)
    g.fit(X_in, acc)
    loc = {"add": lambda a, b: a + b, "sub": lambda a, b: a - b, "mul": lambda a, b: a * b,
           "X0": X, "X1": V}
    expr = sympy.sympify(str(g._program), locals=loc)
    return expr, g.predict, int(g._program.length_)


def _heldout_error(predict, truth_fn, trace):
    Z = np.c_[trace.variables["x"][:, 0], trace.variables["v"][:, 0]]
    pred = np.asarray(predict(Z), np.float64).ravel()
    true = truth_fn(Z)
    return float(np.sqrt(np.mean((pred - true) ** 2)) / np.sqrt(np.mean(true ** 2)))


def _ours(trace, noise, seed, max_iterations, rel_tol=1e-3):
    rms = float(np.sqrt(np.mean(trace.thetas ** 2)))
    spec = pm.Spec(actions={"accel": 1}, e_max=(rel_tol + 2 * noise) * rms)
    res = pm.induce(trace, spec, key=jax.random.key(seed), max_iterations=max_iterations)

    def predict(Z):
        tr = pm.Trace({"x": Z[:, 0], "v": Z[:, 1]}, ["accel"] * len(Z), np.zeros(len(Z)))
        return pm.execute(res.program, tr)[1][:, 0]
    return res, predict


@register("pimachine-physics", cost=51, description="pi-machine: laws of motion from 1 s traces, "
          "vs PySINDy, pyoperon, gplearn", thesis="Fig. 41, sec. 5.5.1",
          settings={"systems": Setting(2, 20, "random oscillators per noise level"),
                    "iterations": Setting(30, 60, "A* iterations per law")})
def run(ctx):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    quick = ctx.quick
    n_sys = ctx.settings["systems"]
    noises = (0.0, 1e-3, 1e-2)
    max_it = ctx.settings["iterations"]
    rng = np.random.default_rng(0)
    methods = ("pi-machine", "PySINDy", "pyoperon", "gplearn")
    stats = {(m, nz): [] for m in methods for nz in noises}
    curves = {}
    compile_s = 0.0
    t_suite = time.perf_counter()
    for nz in noises:
        for i in range(n_sys):
            k1, k2 = -rng.uniform(1.0, 10.0), -rng.uniform(0.1, 1.0)
            x0 = rng.uniform(0.5, 1.5)
            trace = simulate_oscillator(k1, k2, x0=x0, noise=nz, rng=rng)
            held = simulate_oscillator(k1, k2, x0=-0.7, v0=1.0)
            truth = (lambda a, b: (lambda Z: a * Z[:, 0] + b * Z[:, 1]))(k1, k2)
            Xin = np.c_[trace.variables["x"][:, 0], trace.variables["v"][:, 0]]
            acc = trace.thetas[:, 0].astype(np.float64)
            res, pred = _ours(trace, nz, i, max_it)
            compile_s += res.compile_seconds
            exact, cerr = _exactness(_program_sympy(res.program), k1, k2)
            stats[("pi-machine", nz)].append(dict(
                exact=exact, coef_err=cerr, heldout=_heldout_error(pred, truth, held),
                size=res.program.size, seconds=res.seconds - res.compile_seconds,
                iterations=res.iterations))
            if nz == 0.0 and i == 0:
                curves["oscillator"] = res
            for name, fit in (("PySINDy", lambda X=Xin, a=acc: _sindy(X, a)),
                              ("pyoperon", lambda X=Xin, a=acc, s=i: _operon(X, a, s)),
                              ("gplearn", lambda X=Xin, a=acc, s=i: _gplearn(X, a, s, quick))):
                t0 = time.perf_counter()
                expr, predict, size = fit()
                secs = time.perf_counter() - t0
                exact, cerr = _exactness(expr, k1, k2)
                stats[(name, nz)].append(dict(exact=exact, coef_err=cerr,
                                              heldout=_heldout_error(predict, truth, held),
                                              size=size, seconds=secs, iterations=math.nan))
        ctx.log(f"noise {nz:g}: {n_sys} systems done ({time.perf_counter() - t_suite:.0f} s)")
    table = []
    for nz in noises:
        for m in methods:
            rows = stats[(m, nz)]
            table.append({
                "system": "oscillator", "noise": nz, "method": m,
                "exact": f"{sum(r['exact'] for r in rows)}/{len(rows)}",
                "coef_err_median": float(np.median([r["coef_err"] for r in rows])),
                "heldout_rel_err": float(np.median([r["heldout"] for r in rows])),
                "size": float(np.median([r["size"] for r in rows])),
                "seconds_mean": float(np.mean([r["seconds"] for r in rows])),
                "iterations_mean": float(np.mean([r["iterations"] for r in rows])),
            })
    # pendulum: small amplitude (the small-angle law is the exact answer in this DSL) and large
    pend_rows = []
    for label, th0 in (("pendulum 0.2 rad", 0.2), ("pendulum 2.0 rad", 2.0)):
        trace = simulate_pendulum(9.8, theta0=th0)
        held = simulate_pendulum(9.8, theta0=-0.8 * th0)
        truth = lambda Z: -9.8 * np.sin(Z[:, 0])  # noqa: E731
        # match within 1%: sin(0.2) differs from 0.2 by 0.7% (the small-angle law)
        # the large swing has no exact law in this DSL: quick mode shows the search's best
        # within a few iterations rather than the same miss after many
        res, pred = _ours(trace, 0.0, 7, (20 if th0 == 0.2 else 8) if quick else 40,
                          rel_tol=1e-2)
        compile_s += res.compile_seconds
        if th0 == 0.2:
            curves["pendulum"] = res
        e_ours = _heldout_error(pred, truth, held)
        Xin = np.c_[trace.variables["x"][:, 0], trace.variables["v"][:, 0]]
        acc = trace.thetas[:, 0].astype(np.float64)
        row = {"system": label, "method": "pi-machine",
               "program": str(res.program.rounded(3)), "heldout_rel_err": e_ours,
               "iterations": res.iterations,
               "seconds": res.seconds - res.compile_seconds, "matched": res.matched}
        pend_rows.append(row)
        for name, fit in (("PySINDy", lambda X=Xin, a=acc: _sindy(X, a)),
                          ("pyoperon", lambda X=Xin, a=acc: _operon(X, a, 0)),
                          ("gplearn", lambda X=Xin, a=acc: _gplearn(X, a, 0, quick))):
            t0 = time.perf_counter()
            expr, predict, size = fit()
            pend_rows.append({"system": label, "method": name,
                              "program": str(sympy.N(sympy.expand(expr), 3)),
                              "heldout_rel_err": _heldout_error(predict, truth, held),
                              "seconds": time.perf_counter() - t0})
    # Fig. 41: log error vs iteration with the 3 best programs
    fig, axes = plt.subplots(1, 2, figsize=(12, 4.5))
    for ax, (name, res), color in zip(axes, curves.items(), ("tab:blue", "tab:red"),
                                      strict=False):
        h = res.history
        its = np.array(h["iteration"])
        ax.semilogy(its, np.maximum(np.array(h["best_loss"], float), 1e-6), "-o", color=color,
                    label="best loss so far")
        ax.semilogy(its, np.maximum(np.array(h["popped_loss"], float), 1e-6), "x", color="gray",
                    label="popped candidate")
        ax.semilogy([b.iteration for b in res.best[:3]],
                    [max(b.loss, 1e-6) for b in res.best[:3]], "*", color="k", ms=9,
                    label="3 best programs")
        for j, b in enumerate(res.best[:3]):
            ax.annotate(f"{j + 1}: {b.program.rounded(3)}\nL={b.loss:.3g}",
                        xy=(b.iteration, max(b.loss, 1e-6)),
                        xytext=(0.02, 0.35 - 0.15 * j), textcoords="axes fraction", fontsize=7,
                        arrowprops=dict(arrowstyle="->", lw=0.5))
        ax.set_title(f"{name}: {res.iterations} iterations")
        lo, hi = ax.get_ylim()
        if hi / lo < 100:
            ax.set_ylim(lo / 10, hi * 10)
        ax.set_xlabel("A* iteration")
        ax.set_ylabel("loss L (eq. 55)")
        ax.legend(fontsize=7, loc="upper right")
    fig.suptitle("pi-machine on physical systems (cf. thesis Fig. 41)")
    ctx.savefig(fig, "fig41")
    ours0 = stats[("pi-machine", 0.0)]
    metrics = {
        "osc_exact_pimachine_noise0": sum(r["exact"] for r in ours0) / len(ours0),
        "osc_iterations_mean_noise0": float(np.mean([r["iterations"] for r in ours0])),
        "osc_seconds_mean_noise0": float(np.mean([r["seconds"] for r in ours0])),
        "pendulum_small_iterations": pend_rows[0]["iterations"],
        "pendulum_small_seconds": pend_rows[0]["seconds"],
        "compile_seconds_total": compile_s,
    }
    for m in methods:
        for nz in noises:
            rows = stats[(m, nz)]
            metrics[f"exact_{m}_noise{nz:g}"] = sum(r["exact"] for r in rows) / len(rows)
    notes = [
        "thesis: pendulum 18 iterations, oscillator 146 iterations, 0.6 s/iteration (i7, "
        "Clojure).",
        "pi-machine seconds exclude compilation (reported as compile_seconds_total); peers' "
        "seconds are their fit time.",
        "exact: expanded sympy model, coefficients rounded to 3 significant figures of the "
        "largest, monomials == {x, v} and coefficient error < 5%.",
        "pendulum: x'' = -9.8 sin(x); with +,-,* the small-angle law is the best exact answer "
        "(the 2.0 rad row shows the limit of the DSL).",
    ]
    return {"metrics": metrics, "table": table + pend_rows, "notes": notes}
