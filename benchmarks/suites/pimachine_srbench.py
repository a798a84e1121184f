"""pimachine-srbench: ground-truth symbolic regression (SRBench Feynman + Strogatz-14).

Data are generated here from the formulas (nothing is downloaded): the 100 AI Feynman
equations of FeynmanEquations.csv (1000 points in the CSV's ranges, 75% fit / 25% held out)
and the 7 two-dimensional Strogatz ODE systems (14 targets, x' and y', at the states of 4
integrated trajectories); each problem's data depend only on (seed, noise, name). Every
method gets the same data and wall-time budget per problem, one CPU thread:

- pi-machine: `pm.regress` (top-k batched A*, canonical dedup, closed-form least squares
  for programs linear in their parameters, LM otherwise) with `pm.SR_FUNCTIONS`;
- PySINDy: STLSQ over a polynomial (degree 3) + Fourier library (one sparse regression);
- pyoperon, gplearn, kozax: run in chunks of generations (warm starts) with the model checked
  after each chunk, so their time to the first correct structure is measured the same way.

Metrics per method and noise level: exact recovery (`_srbench.judge`: with symbols positive
where their ranges are and constants rounded to 3 significant figures and made rational, the
difference or the ratio to the truth simplifies to a constant; the verdicts "symbolic" and
"numeric" are counted per method), held-out R^2, model size (sympy tree nodes), median time to
the first correct structure, candidates evaluated.

Settings (`python -m benchmarks pimachine-srbench --help`): `problems`, `noises`, `seeds`,
`budget`, `methods`, peers' populations. Quick: 2 Feynman + 1 Strogatz targets, noise 0, 1
seed, 2 s, pi-machine / PySINDy / pyoperon. Full (the SRBench protocol): all 100 + 14, noise 0 /
1e-3 / 1e-2, 10 seeds, 60 s, every method. Per-problem rows are appended to a JSONL
(`results`); with `resume` (full mode's default) a rerun keeps the rows it finds and runs only
the missing ones, so the protocol can be completed in pieces. JAX compiles (pi-machine, kozax)
happen in an untimed warm-up per process / shape and are reported (the pi-machine meets 3
tape shapes at its default `max_size`, all compiled by `pm.regress(warmup=True)`; a compile
met mid-search would count in its budget); kozax (population 300, 5 Adam steps on the 30
best) fits on the first 300 fit points so it compiles once per variable count. For one
thread per method pin the process (`taskset -c 0`) or give XLA
`--xla_cpu_multi_thread_eigen=false intra_op_parallelism_threads=1`.
"""

from __future__ import annotations

import contextlib
import csv
import io
import json
import re
import time
import warnings
import zlib
from pathlib import Path

import jax
import numpy as np
import sympy

from benchmarks import Setting, register
from benchmarks.suites._srbench import (
    FEYNMAN_15,
    STROGATZ,
    feynman_data,
    feynman_problems,
    judge,
    model_size,
    parse_formula,
    r2_score,
    strogatz_data,
    sympy_numeric,
)
from jaxabs import pimachine as pm

CSV = Path(__file__).resolve().parents[3] / "shared" / "data" / "FeynmanEquations.csv"
METHODS = ("pi-machine", "PySINDy", "pyoperon", "gplearn", "kozax")
STROGATZ_NAMES = tuple(f"{sy.name}_{'xy'[i]}" for sy in STROGATZ for i in (0, 1))
GROUPS = {"feynman15": FEYNMAN_15, "strogatz": STROGATZ_NAMES}  # + "feynman": the whole CSV
SETTINGS = {
    "problems": Setting("I.12.1,II.27.18,vdp_y", "feynman,strogatz",
                        "comma list of problem names (I.18.14, vdp_x) and groups: feynman (all "
                        "100 of the CSV), feynman15, strogatz (14 targets)"),
    "noises": Setting("0", "0,0.001,0.01", "comma list of noise levels (fraction of RMS(y))"),
    "seeds": Setting(1, 10, "seeds per problem and noise (SRBench: 10)"),
    "budget": Setting(2.0, 60.0, "wall seconds per problem per method (compiles excluded)"),
    "methods": Setting("pi-machine,PySINDy,pyoperon", ",".join(METHODS),
                       f"comma list of {', '.join(METHODS)}"),
    "gplearn_population": Setting(500, 1000, "gplearn population size"),
    "kozax_population": Setting(300, 300, "kozax population size"),
    "results": Setting("", "", "per-problem JSONL (empty: OUT/pimachine-srbench.jsonl)"),
    "resume": Setting(False, True, "reuse the rows already in `results` (same problem, noise, "
                      "seed, method, budget) and append only the missing ones"),
    "csv": Setting("", "", "FeynmanEquations.csv (empty: ../shared/data next to the repo)"),
}


def _csv_path(given: str = "") -> Path:
    if given:
        return Path(given)
    for p in (CSV, Path("/work/shared/data/FeynmanEquations.csv")):
        if p.exists():
            return p
    raise FileNotFoundError("FeynmanEquations.csv not found: give --set csv=PATH.")


def _all_feynman(csv_path: Path) -> tuple[str, ...]:
    with open(csv_path, newline="") as f:
        rows = list(csv.reader(f))
    return tuple(r[0] for r in rows[1:] if r and r[0])


def _slice(settings):
    """The run's problems, noises, seeds, methods and budget, from the resolved settings."""
    s = dict(settings)
    csv_path = _csv_path(s["csv"])
    feynman = _all_feynman(csv_path) if csv_path.exists() else FEYNMAN_15
    groups = dict(GROUPS, feynman=feynman)
    names: list[str] = []
    for item in (x.strip() for x in s["problems"].split(",") if x.strip()):
        for n in groups.get(item.lower(), (item,)):
            if n not in names:
                names.append(n)
    unknown = [n for n in names if n not in feynman and n not in STROGATZ_NAMES]
    if unknown or not names:
        raise ValueError(f"pimachine-srbench: setting 'problems' names unknown problems "
                         f"{unknown} (Feynman names like I.18.14, Strogatz like vdp_x, "
                         f"groups {', '.join(sorted(groups))}).")
    alias = {m.lower().replace("-", ""): m for m in METHODS}  # "pimachine" = "pi-machine"
    asked = [m.strip() for m in s["methods"].split(",") if m.strip()]
    bad = [m for m in asked if m.lower().replace("-", "") not in alias]
    if bad or not asked:
        raise ValueError(f"pimachine-srbench: setting 'methods' has unknown methods {bad} "
                         f"(known: {', '.join(METHODS)}).")
    try:
        noises = tuple(float(x) for x in s["noises"].split(",") if x.strip())
    except ValueError:
        raise ValueError(f"pimachine-srbench: setting 'noises' must be a comma list of "
                         f"numbers, got {s['noises']!r}.") from None
    if not noises or any(not (0 <= x < 1) for x in noises):
        raise ValueError(f"pimachine-srbench: setting 'noises' must be numbers in [0, 1), got "
                         f"{s['noises']!r}.")
    if s["seeds"] < 1 or s["budget"] <= 0:
        raise ValueError("pimachine-srbench: settings 'seeds' must be >= 1 and 'budget' > 0, "
                         f"got {s['seeds']} and {s['budget']}.")
    return dict(feynman=tuple(n for n in names if n in feynman),
                strogatz=tuple((n[:-2], "xy".index(n[-1])) for n in names
                               if n in STROGATZ_NAMES),
                noises=noises, seeds=tuple(range(s["seeds"])), budget=float(s["budget"]),
                methods=tuple(m for m in METHODS if m in {alias[a.lower().replace("-", "")]
                                                          for a in asked}),
                csv=csv_path, peer_population=(s["gplearn_population"],
                                               s["kozax_population"]))


# ----------------------------------------------------------------------------- problems
def _rng(seed, noise, name):
    """A generator per (seed, noise, problem): data do not depend on the slice."""
    return np.random.default_rng([seed, int(round(noise * 1e6)), zlib.crc32(name.encode())])


def _problems(sl, seed, noise):
    """Yields the slice's problems for one seed and noise (data generated lazily)."""
    for p in feynman_problems(str(sl["csv"]), sl["feynman"]):
        X, y, yc = feynman_data(p, 1000, _rng(seed, noise, p.name), noise)
        yield dict(name=p.name, set="Feynman", X=X, y=y, y_clean=yc, truth=p.truth(),
                   ranges=dict(zip(p.variables, p.ranges, strict=True)))
    systems = {s.name: s for s in STROGATZ}
    cache = {}
    for name, i in sl["strogatz"]:
        s = systems[name]
        if name not in cache:
            cache[name] = strogatz_data(s, _rng(seed, noise, name), noise=noise)
        X, targets = cache[name]
        y, yc = targets[i]
        ranges = {k: (float(v.min()), float(v.max())) for k, v in X.items()}
        yield dict(name=f"{name}_{'xy'[i]}", set="Strogatz", X=X, y=y, y_clean=yc,
                   truth=s.truth(i), ranges=ranges)


def _split(prob, rng):
    n = len(prob["y"])
    idx = rng.permutation(n)
    tr, te = idx[: int(0.75 * n)], idx[int(0.75 * n):]
    X = prob["X"]
    return ({k: v[tr] for k, v in X.items()}, prob["y"][tr],
            {k: v[te] for k, v in X.items()}, prob["y_clean"][te])


def _symbols(names):
    return {v: sympy.Symbol(v, real=True) for v in names}


# ----------------------------------------------------------------------------- methods
def _ours(Xtr, ytr, budget, seed, noise, check):
    """`pm.regress` with its exact-recovery threshold at noise 0 (above it the noise's mean
    absolute size, 0.8 noise x RMS, plus margin); the shapes were compiled by `_warmup`, and
    a compile met mid-search would count (it is reported as `compile`)."""
    names = list(Xtr)
    rms = float(np.sqrt(np.mean(ytr ** 2)))
    res = pm.regress(Xtr, ytr, key=jax.random.key(seed), max_seconds=budget,
                     e_max=(1e-5 + noise) * rms if noise > 0 else None)
    expr = pm.to_sympy(res.program, symbols=_symbols(names))
    exact = check(expr)
    return dict(expr=expr, seconds=res.seconds,
                found=res.history["found_seconds"] if exact else None,
                evaluated=res.evaluations, text=str(res.program.rounded(4)), exact=exact,
                compile=res.compile_seconds)


def _sindy(Xtr, ytr, budget, seed, noise, check):
    import pysindy as ps
    names = list(Xtr)
    t0 = time.perf_counter()
    A = np.stack([Xtr[k] for k in names], 1)
    lib = ps.PolynomialLibrary(degree=3) + ps.FourierLibrary(n_frequencies=1)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        theta = lib.fit_transform(A)
        feats = lib.get_feature_names(input_features=names)
        opt = ps.STLSQ(threshold=0.02, alpha=1e-6, max_iter=50)
        opt.fit(np.asarray(theta), ytr[:, None])
    coef = np.asarray(opt.coef_)[0]
    syms = _symbols(names)
    expr = sympy.Integer(0)
    for c, f in zip(coef, feats, strict=True):
        if c != 0:
            text = re.sub(r"(?<=[\w)])\s+(?=[\w(])", "*", f.strip())
            expr = expr + sympy.Float(float(c), 8) * parse_formula(text, syms)
    seconds = time.perf_counter() - t0
    exact = check(expr)
    return dict(expr=expr, seconds=seconds, found=seconds if exact else None,
                evaluated=len(feats), text=str(expr)[:80], exact=exact)


def _chunked(step, budget, check):
    """Runs `step() -> (expr, n_evaluated)` until the budget, checking exactness per chunk."""
    t0 = time.perf_counter()
    found, expr, evaluated, exact, t_check = None, None, 0, False, 0.0
    while True:
        expr, n = step()
        evaluated += n
        elapsed = time.perf_counter() - t0 - t_check  # the benchmark's checks are not timed
        tc = time.perf_counter()
        exact = check(expr)
        t_check += time.perf_counter() - tc
        if exact:
            found = elapsed
            break
        if elapsed >= budget:
            break
    return dict(expr=expr, seconds=time.perf_counter() - t0 - t_check, found=found,
                evaluated=evaluated,
                text=str(expr)[:80] if expr is not None else "", exact=exact)


def _operon(Xtr, ytr, budget, seed, noise, check):
    from pyoperon.sklearn import SymbolicRegressor
    names = list(Xtr)
    A = np.stack([Xtr[k] for k in names], 1)
    r = SymbolicRegressor(allowed_symbols="add,sub,mul,div,sin,cos,exp,log,sqrt,square,"
                          "constant,variable", population_size=1000, generations=10,
                          max_length=30, n_threads=1, random_state=seed, warm_start=True,
                          max_evaluations=10 ** 9)
    syms = _symbols(names)

    def step():
        r.fit(A, ytr)
        text = r.get_model_string(r.model_, 8, names)
        try:
            e = parse_formula(text, syms)
        except (ValueError, RecursionError):
            e = None
        return e, int(r.stats_.get("evaluation_count", 0))
    return _chunked(step, budget, check)


def _gplearn(Xtr, ytr, budget, seed, noise, check):
    from gplearn.genetic import SymbolicRegressor
    names = list(Xtr)
    A = np.stack([Xtr[k] for k in names], 1)
    g = SymbolicRegressor(population_size=_POP[0], generations=0, warm_start=True,
                          function_set=("add", "sub", "mul", "div", "sin", "cos", "log",
                                        "sqrt"),
                          parsimony_coefficient=0.001, random_state=seed, n_jobs=1,
                          stopping_criteria=0.0)
    syms = {f"X{i}": sympy.Symbol(v, real=True) for i, v in enumerate(names)}
    protected = {"log": lambda a: sympy.log(sympy.Abs(a)),   # gplearn's protected functions
                 "sqrt": lambda a: sympy.sqrt(sympy.Abs(a))}

    def step():
        g.set_params(generations=g.generations + 1)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            g.fit(A, ytr)
        try:
            e = parse_formula(str(g._program), syms, functions=protected)
        except (ValueError, RecursionError):
            e = None
        return e, g.population_size
    return _chunked(step, budget, check)


_KOZAX: dict = {}
_POP = [1000, 300]  # gplearn, kozax population sizes (set per slice)
KOZAX_POINTS = 300  # kozax fits on the first 300 fit points: one compile per variable count


def _kozax(Xtr, ytr, budget, seed, noise, check):
    import jax.numpy as jnp
    import jax.random as jr
    names = list(Xtr)
    generic = [f"x{i}" for i in range(len(names))]
    data = (jnp.asarray(np.stack([Xtr[k][:KOZAX_POINTS] for k in names], 1), jnp.float32),
            jnp.asarray(ytr[:KOZAX_POINTS], jnp.float32))
    key = (len(names), int(data[1].shape[0]), _POP[1])
    compile_s = 0.0
    k = jr.PRNGKey(seed)
    k, k0 = jr.split(k)
    if key not in _KOZAX:
        from kozax.fitness_functions.SR_fitness_function import (
            SymbolicRegressionFitnessFunction,
        )
        from kozax.genetic_programming import GeneticProgramming
        ops = [{"string": "+", "fn": lambda a, b: jnp.add(a, b), "arity": 2},
               {"string": "-", "fn": lambda a, b: jnp.subtract(a, b), "arity": 2},
               {"string": "*", "fn": lambda a, b: jnp.multiply(a, b), "arity": 2},
               {"string": "/", "fn": lambda a, b: jnp.divide(a, b), "arity": 2},
               {"string": "sin", "fn": lambda a: jnp.sin(a), "arity": 1},
               {"string": "cos", "fn": lambda a: jnp.cos(a), "arity": 1},
               {"string": "**2", "fn": lambda a: a ** 2, "arity": 1}]
        t_c = time.perf_counter()
        with contextlib.redirect_stdout(io.StringIO()):
            gp = GeneticProgramming(num_generations=1, population_size=_POP[1],
                                    fitness_function=SymbolicRegressionFitnessFunction(),
                                    operator_list=ops, variable_list=[generic], max_nodes=15,
                                    max_init_depth=4, constant_optimization=True,
                                    constant_optimization_steps=5, optimize_constants_elite=30,
                                    device_type="cpu")
            gp.reset()
            gp._warm_up_jit_functions(gp.initialize_population(k0), data)  # untimed compile
        compile_s = time.perf_counter() - t_c
        _KOZAX[key] = gp
    gp = _KOZAX[key]
    gp.reset()
    syms = {g: sympy.Symbol(v, real=True) for g, v in zip(generic, names, strict=True)}
    state = {"pop": gp.initialize_population(k0), "key": k}

    def step():
        kk, ke, ks = jr.split(state["key"], 3)
        state["key"] = kk
        fit, p = gp.evaluate_population(state["pop"], data, ke)
        state["pop"] = gp.evolve_population(p, fit, ks)
        pf_fit, pf_sol = gp.pareto_front
        best = int(np.argmin(np.asarray(pf_fit).reshape(len(pf_sol), -1)[:, 0]))
        text = gp.tree_to_string(pf_sol[best][0])
        try:
            e = parse_formula(text, syms)
        except (ValueError, RecursionError):
            e = None
        return e, gp.population_size
    out = _chunked(step, budget, check)
    out["compile"] = compile_s
    return out


RUNNERS = {"pi-machine": _ours, "PySINDy": _sindy, "pyoperon": _operon, "gplearn": _gplearn,
           "kozax": _kozax}


def _warmup():
    """Compiles the pi-machine's shapes (`pm.regress(warmup=True)`) once (untimed, reported)."""
    t0 = time.perf_counter()
    rng = np.random.default_rng(123)
    X = {k: rng.uniform(1, 5, 1000) for k in "abcd"}
    y = X["a"] * X["b"] * np.exp(-X["c"]) / X["d"]
    pm.regress(X, y, key=jax.random.key(0), max_iterations=1, warmup=True)
    return time.perf_counter() - t0


# ----------------------------------------------------------------------------- suite
_KEY = ("problem", "noise", "seed", "method", "budget")


def _row_key(r):
    return (r["problem"], float(r["noise"]), int(r["seed"]), r["method"], float(r["budget"]))


def _load_rows(path: Path) -> dict:
    """Rows of a results JSONL by key (the last one of a key wins; torn lines are skipped)."""
    out = {}
    if not path.exists():
        return out
    for line in path.read_text().splitlines():
        try:
            r = json.loads(line)
            out[_row_key(r)] = r
        except (ValueError, KeyError, TypeError):
            continue  # a line cut by an interrupted run
    return out


def _solve(m, prob, Xtr, ytr, Xte, yte, budget, seed, noise):
    """One method on one problem: the result row (without the key fields)."""
    verdicts = {}  # one verdict per model: the row's `exact` and `judge` agree

    def check(expr):
        verdicts[str(expr)] = v = judge(expr, prob["truth"], prob["ranges"])
        return v != "no"
    try:
        out = RUNNERS[m](Xtr, ytr, budget, seed, noise, check)
    except Exception as e:  # a peer crashing on one problem is a failure
        out = dict(expr=None, seconds=float("nan"), found=None, evaluated=0,
                   text=f"error: {type(e).__name__}: {e}"[:80], exact=False)
    expr = out["expr"]
    try:
        pred = sympy_numeric(expr, Xte) if expr is not None else None
        r2 = r2_score(pred, yte) if pred is not None else float("-inf")
        size = model_size(expr) if expr is not None else 0
    except (ValueError, TypeError, ArithmeticError, RecursionError):
        r2, size = float("-inf"), 0
    verdict = verdicts.get(str(expr), "no") if out["exact"] else "no"
    return dict(set=prob["set"], exact=bool(out["exact"]), judge=verdict, r2=r2, size=size,
                seconds=out["seconds"], found_s=out["found"], evaluated=out["evaluated"],
                compile_s=out.get("compile", 0.0), model=out["text"])


@register("pimachine-srbench", cost=15, exclusive=True,
          description="pi-machine beyond the thesis: SRBench ground-truth "
          "recovery (all 100 Feynman equations, Strogatz-14, noise 0 / 1e-3 / 1e-2) vs PySINDy, "
          "pyoperon, gplearn, kozax; resumable per-problem JSONL",
          thesis="ch. 5 extended (richer DSL); SRBench 2021 targets", settings=SETTINGS)
def run(ctx):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    sl = _slice(ctx.settings)
    _POP[:] = sl["peer_population"]
    methods = list(sl["methods"])
    budget = sl["budget"]
    path = Path(ctx.settings["results"] or ctx.out_dir / "pimachine-srbench.jsonl")
    done = _load_rows(path) if ctx.settings["resume"] else {}
    if not ctx.settings["resume"]:
        path.write_text("")
    warm = _warmup() if "pi-machine" in methods else 0.0
    n_all = len(sl["feynman"]) + len(sl["strogatz"])
    ctx.log(f"{len(sl['feynman'])} Feynman + {len(sl['strogatz'])} Strogatz, noise "
            f"{sl['noises']}, seeds {len(sl['seeds'])}, budget {budget:g} s, methods "
            f"{methods}; {len(done)} rows in {path}; pi-machine warm-up (compile) {warm:.1f} s")
    rows = []
    with open(path, "a") as f:
        for noise in sl["noises"]:
            for seed in sl["seeds"]:
                for k, prob in enumerate(_problems(sl, seed, noise)):
                    Xtr, ytr, Xte, yte = _split(prob, np.random.default_rng(seed))
                    for m in methods:
                        key = (prob["name"], noise, seed, m, budget)
                        if key in done:
                            rows.append(done[key])
                            continue
                        r = dict(zip(_KEY, key, strict=True),
                                 **_solve(m, prob, Xtr, ytr, Xte, yte, budget, seed, noise))
                        f.write(json.dumps({k2: (v if not isinstance(v, float) or
                                                 np.isfinite(v) else str(v))
                                            for k2, v in r.items()}) + "\n")
                        f.flush()
                        rows.append(r)
                        ctx.log(f"[{k + 1}/{n_all}] {prob['name']:>11} noise {noise:g} seed "
                                f"{seed} {m:>10}: exact={r['exact']!s:5} ({r['judge']}) "
                                f"R2={r['r2']:.4f} size={r['size']} t={r['seconds']:.1f}s  "
                                f"{r['model'][:50]}")
    rows = [dict(r, r2=float(r["r2"])) for r in rows]
    summary = _summary(rows, methods, sl)
    fig, axes = plt.subplots(1, 2, figsize=(11, 4))
    for ax, s in zip(axes, ("Feynman", "Strogatz"), strict=True):
        vals = [next((r["exact_%"] for r in summary if r["set"] == s and r["method"] == m
                      and r["noise"] == sl["noises"][0]), 0.0) for m in methods]
        ax.bar(methods, vals, color=["C3" if m == "pi-machine" else "C0" for m in methods])
        ax.axhline(70 if s == "Feynman" else 50, color="k", ls="--", lw=1,
                   label="target (issue 25)")
        ax.set_ylim(0, 118)
        ax.set_ylabel("exact recovery (%)")
        ax.set_title(f"{s} (noise {sl['noises'][0]:g}, {budget:g} s/problem)")
        ax.legend(loc="upper center", fontsize=8, frameon=False)
        ax.tick_params(axis="x", rotation=20)
    fig.tight_layout()
    ctx.savefig(fig, "pimachine_srbench_recovery")
    plt.close(fig)
    metrics, notes = _targets(summary, rows, methods, sl)
    notes.insert(0, f"{len(sl['feynman'])} Feynman + {len(sl['strogatz'])} Strogatz targets; "
                 f"budget {budget:g} s per problem per method, one thread; pi-machine compile "
                 f"warm-up {warm:.1f} s (untimed), kozax compiles per problem shape (untimed); "
                 f"per-problem rows in {path.name}")
    per_problem = [{k: r[k] for k in ("set", "problem", "noise", "seed", "method", "exact",
                                      "judge", "r2", "size", "seconds", "found_s", "model")}
                   for r in rows]
    return {"metrics": metrics, "table": summary, "tables": {"per problem": per_problem},
            "timings": {"warmup_s": warm}, "notes": notes}


def _summary(rows, methods, sl):
    out = []
    for s in ("Feynman", "Strogatz"):
        for noise in sl["noises"]:
            for m in methods:
                rs = [r for r in rows if r["set"] == s and r["noise"] == noise and
                      r["method"] == m]
                if not rs:
                    continue
                found = [r["found_s"] for r in rs if r["found_s"] is not None]
                r2 = [r["r2"] for r in rs]
                out.append({"set": s, "noise": noise, "method": m, "problems": len(rs),
                            "exact_%": 100.0 * np.mean([r["exact"] for r in rs]),
                            "median_R2": float(np.median(r2)),
                            "median_size": float(np.median([r["size"] for r in rs])),
                            "median_time_to_structure_s": float(np.median(found))
                            if found else None,
                            "median_evaluated": float(np.median([r["evaluated"] for r in rs])),
                            "judged_symbolic": sum(r.get("judge") == "symbolic" for r in rs),
                            "judged_numeric": sum(r.get("judge") == "numeric" for r in rs),
                            "median_seconds": float(np.nanmedian([float(r["seconds"])
                                                                  for r in rs]))})
    return out


def _targets(summary, rows, methods, sl):
    metrics, notes = {}, []

    def get(s, m, k, noise=0.0):
        for r in summary:
            if r["set"] == s and r["method"] == m and r["noise"] == noise:
                return r[k]
        return None
    if "pi-machine" not in methods or 0.0 not in sl["noises"]:
        return metrics, notes
    fe = get("Feynman", "pi-machine", "exact_%")
    st = get("Strogatz", "pi-machine", "exact_%")
    metrics["feynman_exact_pct"] = fe
    metrics["strogatz_exact_pct"] = st
    peers_fe = {m: get("Feynman", m, "exact_%") for m in methods if m != "pi-machine"}
    metrics["feynman_exact_pct_peers"] = peers_fe
    if fe is not None:
        ok = fe >= 70.0 and all(v is None or fe >= v for v in peers_fe.values())
        notes.append(f"target Feynman >= 70% and >= every peer: {fe:.0f}% vs "
                     f"{ {k: round(v) for k, v in peers_fe.items() if v is not None} } -> "
                     f"{'met' if ok else 'missed'} ({len(sl['feynman'])} equations)")
    if st is not None:
        notes.append(f"target Strogatz >= 50%: {st:.0f}% -> {'met' if st >= 50 else 'missed'}")
    hi = get("Feynman", "pi-machine", "exact_%", 1e-2)
    hi_op = get("Feynman", "pyoperon", "exact_%", 1e-2)
    if hi is not None and hi_op is not None:
        metrics["feynman_exact_pct_noise_1e-2"] = {"pi-machine": hi, "pyoperon": hi_op}
        notes.append(f"target at noise 1e-2 exact >= 2x pyoperon's: {hi:.0f}% vs {hi_op:.0f}% "
                     f"-> {'met' if hi >= 2 * hi_op and hi > 0 else 'missed'}")
    if "pyoperon" in methods:
        ours = [r for r in rows if r["method"] == "pi-machine" and r["noise"] == 0.0]
        op = {(r["problem"], r["seed"]): r for r in rows if r["method"] == "pyoperon" and
              r["noise"] == 0.0}
        t_ours = [r["found_s"] for r in ours if r["found_s"] is not None]
        t_op = [r["found_s"] for r in op.values() if r["found_s"] is not None]
        both = [(r["found_s"], op[(r["problem"], r["seed"])]["found_s"]) for r in ours
                if r["found_s"] is not None and op.get((r["problem"], r["seed"])) and
                op[(r["problem"], r["seed"])]["found_s"] is not None]
        m_ours = float(np.median(t_ours)) if t_ours else None
        m_op = float(np.median(t_op)) if t_op else None
        metrics["median_time_to_structure_s"] = m_ours
        metrics["median_time_to_structure_s_pyoperon"] = m_op
        if both:
            a, b = np.median([x for x, _ in both]), np.median([y for _, y in both])
            metrics["paired_median_time_to_structure_s"] = {"pi-machine": float(a),
                                                            "pyoperon": float(b),
                                                            "problems": len(both)}
            notes.append(f"paired: median time to correct structure over the {len(both)} "
                         f"problems both solved: {a:.2f} s vs pyoperon {b:.2f} s")
        if m_ours is not None:
            ok = m_op is None or m_ours < m_op
            notes.append(f"target median time to correct structure below pyoperon's: "
                         f"{m_ours:.2f} s vs {m_op if m_op is None else round(m_op, 2)} s "
                         f"(over each method's solved problems) -> {'met' if ok else 'missed'}")
    return metrics, notes
