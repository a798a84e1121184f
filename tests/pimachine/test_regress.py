"""pm.regress: a match is exact recovery, the time budget governs, warm-up, 2-D targets."""

import time

import jax
import numpy as np
import pytest

from jaxabs import pimachine as pm
from jaxabs.pimachine import _batched as B

LIN = pm.BatchedSearch(max_nonlinear=0, fit_points=64, top_k=4,  # closed forms only: no
                       power_law=False)                           # compile, no seed


def test_default_threshold_refuses_an_approximate_law():
    """y = x z + 0.02 x^2: at 1% of RMS (the old default) x (z + 0.033) is a match (mean error
    0.3% of RMS); at the default only the exact law is."""
    rng = np.random.default_rng(0)
    X = {"x": rng.uniform(1, 2, 300), "z": rng.uniform(1, 2, 300)}
    y = X["x"] * X["z"] + 0.02 * X["x"] ** 2
    rms = np.sqrt(np.mean(y ** 2))
    loose = pm.regress(X, y, key=jax.random.key(0), functions=("+", "*"), config=LIN,
                       e_max=0.01 * rms, max_iterations=6)
    assert loose.matched and str(loose.program.rounded(2)) == "(y (* x (+ 0.033 z)))"
    res = pm.regress(X, y, key=jax.random.key(0), functions=("+", "*"), config=LIN,
                     max_iterations=6)
    assert res.e_max == pytest.approx(1e-5 * rms, rel=1e-9)
    assert res.matched and res.loss <= res.e_max
    assert str(res.program.rounded(3)) == "(y (* x (+ (* 0.02 x) z)))"
    short = pm.regress(X, y, key=jax.random.key(0), functions=("+", "*"), config=LIN,
                       max_iterations=2)  # the approximation only: not a match
    assert not short.matched and short.loss > 100 * short.e_max, short.program


def test_default_threshold_accepts_the_exact_law():
    rng = np.random.default_rng(1)
    X = {"x": rng.uniform(1, 5, 300), "z": rng.uniform(1, 5, 300)}
    y = 2.5 * X["x"] * X["z"] + 0.5 * X["x"]
    res = pm.regress(X, y, key=jax.random.key(0), functions=("+", "*"), config=LIN,
                     max_iterations=6)
    assert res.matched and res.loss <= res.e_max, res.program
    np.testing.assert_allclose(pm.numpy_eval(res.program, X)[0][:, 0], y, rtol=1e-5)


def test_max_seconds_governs_without_max_iterations():
    """No law in reach (sin without sin): without max_iterations the search runs to its
    budget (3x what 100 iterations take here), past the 100 iterations that used to cap it."""
    x = np.linspace(0.5, 3.0, 16)
    cfg = pm.BatchedSearch(max_nonlinear=0, top_k=1, max_children=4, fit_points=16)
    kw = dict(key=jax.random.key(0), functions=("+", "*"), config=cfg)
    capped = pm.regress({"x": x}, np.sin(3 * x), **kw)  # no budget: 100 iterations
    assert capped.iterations == 100 and not capped.matched
    budget = 3 * capped.seconds + 0.1
    t0 = time.perf_counter()
    res = pm.regress({"x": x}, np.sin(3 * x), max_seconds=budget, **kw)
    wall = time.perf_counter() - t0
    assert not res.matched and res.iterations > 100, res.iterations
    assert budget <= res.seconds < 1.5 * budget and wall < 2 * budget + 1.0


def test_two_dimensional_targets_are_refused_with_the_column_recipe():
    x = np.linspace(1, 2, 8)
    with pytest.raises(ValueError, match=r"pm.regress: `y` must be an array of rank 1 \(one "
                       r"target \[T\]\), got shape \(8, 2\); regress each column"):
        pm.regress({"x": x}, np.stack([x, x], 1), key=jax.random.key(0))
    with pytest.raises(TypeError, match=r"pm.regress: `warmup` must be"):
        pm.regress({"x": x}, x, key=jax.random.key(0), warmup=1)
    with pytest.raises(ValueError, match=r"pm.regress: `max_iterations` must be"):
        pm.regress({"x": x}, x, key=jax.random.key(0), max_iterations=0)


def _ctx(n_vars=3, max_size=None):
    rng = np.random.default_rng(0)
    X = {f"x{i}": rng.uniform(1, 2, 64) for i in range(n_vars)}
    trace = pm.Trace(X, ["y"] * 64, X["x0"])
    spec = pm.Spec(actions={"y": 1}, functions=pm.SR_FUNCTIONS, e_max=1e-5)
    return B._Ctx(trace, spec, B.BatchedSearch(), jax.random.key(0),
                  pm.SearchConfig(max_size=max_size))


def test_warm_up_expressions_cover_every_shape_of_a_search():
    """Every program within max_size falls in a shape that warm-up compiles (3 at 15 nodes)."""
    ctx = _ctx()
    warm = {ctx.capacity(np.array([B.measure(ctx.program(e))])) for e in B._warm_exprs(ctx)}
    assert {(c.N, c.S, c.P, c.V) for c in warm} == {(8, 4, 4, 4), (16, 8, 4, 8), (16, 8, 8, 8)}
    seen, props = set(), ctx.props
    frontier = [None]
    for _ in range(3):  # three generations of children (a sample), sizes up to max_size
        nxt = []
        for parent in frontier:
            for ch in props.children(parent):
                ch = B._linearise(ch)
                if B._stats(ch)[3] <= ctx.max_size:
                    nxt.append(ch)
        frontier = nxt[::max(1, len(nxt) // 12)]
        for ch in nxt:
            seen.add(ctx.capacity(np.array([B.measure(ctx.program(ch))])))
    assert seen <= warm, seen - warm
    big = _ctx(max_size=31)
    assert {c.N for c in (big.capacity(np.array([B.measure(big.program(e))]))
                          for e in B._warm_exprs(big))} == {8, 16, 32}


@pytest.mark.slow
def test_warmup_leaves_no_compile_to_the_search():
    rng = np.random.default_rng(2)
    X = {"x": rng.uniform(-2, 2, 200)}
    y = np.sin(1.3 * X["x"])
    res = pm.regress(X, y, key=jax.random.key(1), functions=("+", "*", "sin", "exp"),
                     config=pm.BatchedSearch(fit_points=64, top_k=4), max_iterations=6,
                     warmup=True)
    assert res.history["nonlinear_fits"] > 0 and res.compile_seconds == 0.0
    assert res.history["warmup_seconds"] > 0
    assert res.matched, res.program


def test_diversity_archive_expands_elites_and_resumes_exactly():
    rng = np.random.default_rng(1)
    x, z = rng.uniform(0.5, 2.0, 32), rng.uniform(0.5, 2.0, 32)
    tr = pm.Trace({"x": x, "z": z}, ["y"] * 32, x * z * z + 3 * x)
    spec = pm.Spec(actions={"y": 1}, functions=pm.SR_FUNCTIONS, e_max=1e-6)
    cfg = pm.BatchedSearch(fit_points=32, top_k=2, max_children=80, max_nonlinear=0,
                           diversity=2)
    key = jax.random.key(2)
    st = pm.SearchState.init(tr, spec, key=key, search=cfg).step()
    m = st.memory
    assert len(m["frontier"]) == 4  # top_k by cost + 2 archive elites
    cells = {B._cell(nd) for nd in m["archive"].values()}
    assert len(cells) == len(m["archive"]) > 4
    for cell, nd in m["archive"].items():  # each elite is the lowest loss of its cell
        assert cell == (B._stats(nd.template)[3], nd.template.fn if isinstance(
            nd.template, pm.Call) else type(nd.template).__name__)
    text = st.to_json()
    assert '"archive"' in text and '"expanded"' in text
    back = pm.SearchState.from_json(text, tr, spec, key=key, search=cfg)
    a, b = st.step().step(), back.step().step()
    assert a.history["popped"] == b.history["popped"]
    assert a.history["candidates"] == b.history["candidates"]
    assert str(a.result().program) == str(b.result().program)
    plain = pm.SearchState.init(tr, spec, key=key, search=pm.BatchedSearch(
        fit_points=32, top_k=2, max_children=80, max_nonlinear=0)).step()
    assert len(plain.memory["frontier"]) == 2 and not plain.memory["archive"]
    with pytest.raises(ValueError, match="diversity"):
        pm.BatchedSearch(diversity=-1)


def test_power_law_seed_finds_a_product_of_powers_first():
    """q**2 a**2 / (6 pi eps c**3) (Feynman I.32.5): the seed is the first child, a match."""
    rng = np.random.default_rng(3)
    X = {k: rng.uniform(1, 5, 400) for k in ("q", "a", "epsilon", "c")}
    X["theta"] = rng.uniform(-1, 1, 400)  # changes sign: left out of the power law
    y = X["q"] ** 2 * X["a"] ** 2 / (6 * np.pi * X["epsilon"] * X["c"] ** 3)
    res = pm.regress(X, y, key=jax.random.key(0), max_iterations=1)
    assert res.matched and res.evaluations == 1, res.program
    assert str(res.program.rounded(3)) == \
        "(y (* 0.0531 (/ (* (square q) (square a)) (* epsilon (cube c)))))"
    (expr, key, st), = B._power_law_seeds(_ctx_for({"x": X["q"], "r": X["a"]},
                                                   X["q"] * np.sqrt(X["a"])))
    assert expr.fn == "*" and isinstance(expr.args[0], pm.Param)
    assert expr.args[1] == pm.Call("*", (pm.Var("x"), pm.Call("sqrt", (pm.Var("r"),))))
    assert st == B._stats(expr) and key == pm.fast_key(expr)
    assert B._power_law_seeds(_ctx_for({"x": X["q"]}, X["theta"])) == []  # y changes sign
    assert B._power_law_seeds(_ctx_for({"x": X["theta"]}, X["q"])) == []  # no power law
    assert pm.BatchedSearch().power_law and not LIN.power_law


def _ctx_for(X, y):
    trace = pm.Trace(X, ["y"] * len(y), y)
    spec = pm.Spec(actions={"y": 1}, functions=pm.SR_FUNCTIONS, e_max=1e-5)
    return B._Ctx(trace, spec, B.BatchedSearch(), jax.random.key(0), pm.SearchConfig())
