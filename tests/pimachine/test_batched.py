"""Batched A*: canonical-form deduplication, closed-form constants, LM, masked fits, search."""

import jax
import numpy as np
import pytest

from jaxabs import pimachine as pm
from jaxabs.pimachine._batched import _Proposals
from jaxabs.pimachine._dsl import iter_nodes
from jaxabs.pimachine._simplify import canonical_key

P = pm.parse
FNS = ("+", "-", "*", "sin", "log")  # one function table: the searches share their compiles


EQUAL = [
    ("(y (* 2.0 (* x z)))", "(y (* (* z -1.0) x))"),
    ("(y (+ x 1.0))", "(y (- x 3.0))"),
    ("(y (+ x (- 1.0 2.0)))", "(y (+ x 4.0))"),
    ("(y (* x x))", "(y (square x))"),
    ("(y (* x (square x)))", "(y (cube x))"),
    ("(y (+ (* 1.0 x) (* 2.0 x)))", "(y (* 3.0 x))"),
    ("(y (/ x (* 2.0 z)))", "(y (* 3.0 (/ x z)))"),
    ("(y (* (* x z) (sin w)))", "(y (* (sin w) (* z x)))"),
    ("(y (log (exp x)))", "(y x)"),
    ("(y (sin (* 2.0 x)))", "(y (sin (* x 5.0)))"),
]
DIFFERENT = [
    ("(y (+ x (- 1.0 2.0)))", "(y x)"),
    ("(y (/ x z))", "(y (* x z))"),
    ("(y (- x x))", "(y 1.0)"),
    ("(y (+ (* 1.0 x) (* 2.0 z)))", "(y (* 3.0 (+ x z)))"),
    ("(y (* (pi) x))", "(y x)"),
    ("(y (sin (* 2.0 x)))", "(y (sin x))"),
    ("(y (- x z))", "(y (+ x z))"),
    ("(y (+ x x))", "(y x)"),
    ("(y (/ x x))", "(y 1.0)"),
]


@pytest.mark.parametrize("a,b", EQUAL)
def test_equal_families_share_a_key(a, b):
    assert pm.fast_key(P(a)) == pm.fast_key(P(b))
    if "log" not in a:  # sympy keeps log(exp(x)) for a symbol of unknown sign
        assert canonical_key(P(a)) == canonical_key(P(b))


@pytest.mark.parametrize("a,b", DIFFERENT)
def test_different_families_differ(a, b):
    assert pm.fast_key(P(a)) != pm.fast_key(P(b))
    assert canonical_key(P(a)) != canonical_key(P(b))


def test_fast_key_invariant_to_parameter_values_and_argument_order():
    rng = np.random.default_rng(0)
    props = _Proposals(["x", "z"], ("+", "*", "sin", "/"), "unary")
    exprs = props.children(props.children(None)[7])[:300]

    def perturb(n):
        if isinstance(n, pm.Param):
            return pm.Param((float(rng.normal()),))
        if isinstance(n, pm.Call):
            args = tuple(perturb(a) for a in n.args)
            if n.fn in ("+", "*") and rng.random() < 0.5:
                args = args[::-1]
            return pm.Call(n.fn, args)
        return n
    for e in exprs:
        assert pm.fast_key(e) == pm.fast_key(perturb(e)), e


def test_expansion_deduplication_counts():
    """Children of the empty program over {x, z} and {+, *}: brute-force count of families."""
    props = _Proposals(["x", "z"], ("+", "*"), "unary")
    kids = props.children(None)
    keys = {pm.fast_key(k) for k in kids}
    # leaves P, x, z; (+ P x) (+ P z) (+ x x)=2x (+ x z) (+ z z)=2z; (* P x) (* P z)
    # (* x x) (* x z) (* z z)
    assert len(kids) == 13 and len(keys) == 13
    grand = [c for k in kids for c in props.children(k)]
    gkeys = {pm.fast_key(c) for c in grand}
    assert len(gkeys) < len(grand) / 2  # most grandchildren are duplicates
    # a duplicate key really is the same family: (+ P x) and (+ x P) wrapped both ways
    assert pm.fast_key(P("(y (+ (+ 1.0 x) 2.0))")) == pm.fast_key(P("(y (+ x 7.0))"))


def test_param_degree():
    deg = pm.param_degree
    assert deg(P("(y (* 2.0 (* x z)))").root.arg) == 1
    assert deg(P("(y (+ (* 2.0 x) (/ 3.0 z)))").root.arg) == 1
    assert deg(P("(y (* 2.0 (+ x 1.0)))").root.arg) == 2
    assert deg(P("(y (/ x (+ z 1.0)))").root.arg) == np.inf
    assert deg(P("(y (sin (* 2.0 x)))").root.arg) == np.inf
    assert deg(P("(y (sin x))").root.arg) == 0


def _data(n=200, seed=0):
    rng = np.random.default_rng(seed)
    return {"x": rng.uniform(1, 5, n), "z": rng.uniform(1, 5, n)}


def test_search_finds_a_linear_law_with_dedup():
    X = _data()
    y = 2.0 * X["x"] * X["z"] - 0.5 * X["x"]
    cfg = pm.BatchedSearch(fit_points=64, top_k=4)
    res = pm.regress(X, y, key=jax.random.key(0), functions=FNS, config=cfg,
                     e_max=1e-4 * np.sqrt(np.mean(y ** 2)), max_iterations=6)
    assert res.matched
    pred = pm.numpy_eval(res.program, X)[0][:, 0]
    np.testing.assert_allclose(pred, y, rtol=1e-5)
    err = np.abs(pm.numpy_eval(res.program, X)[0][:, 0] - y).max()
    assert err < 1e-4, res.program  # closed form: constants exact to float precision
    h = res.history
    assert h["total_duplicates"] > 0 and h["linear_fits"] > h["nonlinear_fits"]
    assert 0 <= h["found_seconds"] <= res.seconds


def test_search_with_nonlinear_parameter_and_masked_domain():
    X = _data(seed=1)
    X["x"] = X["x"] - 3.0  # x in [-2, 2]: log(x) / sqrt(x) leave their domains
    y = np.sin(1.3 * X["x"])
    cfg = pm.BatchedSearch(fit_points=64, top_k=4, restarts=2)
    res = pm.regress(X, y, key=jax.random.key(1), functions=FNS, config=cfg,
                     e_max=1e-3, max_iterations=5)
    assert res.matched, res.program
    assert str(res.program.rounded(3)) in ("(y (sin (* 1.3 x)))", "(y (sin (* x 1.3)))")
    assert res.history["nonlinear_fits"] > 0
    # the best programs never include a log(x) fit through out-of-domain points
    for b in res.best:
        assert pm.domain_report(b.program, pm.Trace(
            {k: v.astype(np.float32) for k, v in X.items()}, ["y"] * 200, y)).ok


def test_linear_fit_option_off_uses_lm_everywhere():
    X = _data(seed=2)
    y = 3.0 * X["x"]
    cfg = pm.BatchedSearch(fit_points=64, top_k=2, linear_fit=False, lm_steps=12)
    res = pm.regress(X, y, key=jax.random.key(0), functions=FNS, config=cfg,
                     e_max=1e-3, max_iterations=3)
    assert res.matched and res.history["linear_fits"] == 0
    np.testing.assert_allclose(res.program.params()[0].value[0], 3.0, rtol=1e-4)


def test_bad_inputs():
    X = _data(20)
    tr = pm.Trace({"x": X["x"]}, ["y"] * 20, X["z"])
    with pytest.raises(TypeError, match="trace"):
        pm.induce_batched("x", pm.Spec(actions={"y": 1}), key=jax.random.key(0))
    with pytest.raises(ValueError, match="one action"):
        pm.induce_batched(tr, pm.Spec(actions={"y": 1}, mode="sequence"), key=jax.random.key(0))
    tr2 = pm.Trace({"a": np.zeros((20, 2))}, ["y"] * 20, np.zeros((20, 2)))
    with pytest.raises(ValueError, match="scalar"):
        pm.induce_batched(tr2, pm.Spec(actions={"y": 2}), key=jax.random.key(0))
    with pytest.raises(ValueError, match="top_k"):
        pm.BatchedSearch(top_k=0)
    with pytest.raises(ValueError, match="wrap_partners"):
        pm.BatchedSearch(wrap_partners="some")
    with pytest.raises(ValueError, match="max_iterations"):
        pm.induce_batched(tr, pm.Spec(actions={"y": 1}), key=jax.random.key(0),
                          max_iterations=0)


def test_to_sympy():
    import sympy
    x, z = sympy.symbols("x z")
    e = pm.to_sympy(P("(y (+ (* 1.5 (sin x)) (/ z (pi))))"))
    assert sympy.simplify(e - (1.5 * sympy.sin(x) + z / sympy.pi)) == 0
    with pytest.raises(ValueError, match="sequence"):
        pm.to_sympy(P("(do (a x) (a z))"))




# ----------------------------------------------------------------------------- speed-ups
def _ctx(X, y, **cfg):
    from jaxabs.pimachine._batched import BatchedSearch, _Ctx
    n = len(y)
    trace = pm.Trace({k: np.asarray(v, np.float32) for k, v in X.items()}, ["y"] * n,
                     np.asarray(y, np.float32))
    spec = pm.Spec(actions={"y": 1}, functions=pm.SR_FUNCTIONS,
                   e_max=1e-4 * float(np.sqrt(np.mean(np.square(y)))))
    return _Ctx(trace, spec, BatchedSearch(**cfg), jax.random.key(0), pm.SearchConfig())


def test_host_linear_basis_matches_the_float64_reference():
    """LinearBasis (cached numpy forms) = numpy_eval at p = 0 and unit parameters."""
    from jaxabs.pimachine._linear_host import LinearBasis
    X = _data(50)
    X["x"] = X["x"] - 3.0  # log / sqrt / division leave their domains on some points
    mem = np.stack([X["x"], X["z"]])
    basis = LinearBasis(mem, {"x": 0, "z": 1}, pm.EXTENDED_FUNCTIONS)
    exprs = [P(t).root.arg for t in (
        "(y (+ (* 2.0 (sin x)) (/ 3.0 z)))", "(y (* (log x) (- 1.0 z)))",
        "(y (/ (+ 1.0 (sqrt x)) (- z x)))", "(y (+ (* (pi) x) (exp z)))", "(y (cube x))")]
    for _ in range(2):  # the second pass is served from the subtree cache
        phi, ok, active = basis(exprs, 2)
        for g, e in enumerate(exprs):
            n_p = len(e_params := [q for q in iter_nodes(e) if isinstance(q, pm.Param)])
            assert active[g].sum() == n_p
            v0, ok0 = pm.numpy_eval(_with_params(e, [0.0] * n_p), X)
            np.testing.assert_allclose(phi[g, 0][ok0], v0[ok0, 0], rtol=1e-6, atol=1e-9)
            assert ok[g].tolist() == ok0.tolist()
            for j in range(len(e_params)):
                vj, _ = pm.numpy_eval(_with_params(e, np.eye(n_p)[j]), X)
                np.testing.assert_allclose(phi[g, 1 + j][ok0], (vj - v0)[ok0, 0], rtol=1e-6,
                                           atol=1e-9)
    assert basis.cache  # parameter-free subtrees were cached


def _with_params(e, values):
    from jaxabs.pimachine._batched import _finalise_params
    return _finalise_params(e, values)


@pytest.mark.parametrize("text", ["(y (/ (sin x) 2.0))", "(y (/ x (/ 2.0 z)))",
                                  "(y (/ x (* z 2.0)))", "(y (* 2.0 (+ 1.5 x)))",
                                  "(y (* (- x 1.5) 2.0))", "(y (+ (sin 2.0) x))",
                                  "(y (* (/ x 0.5) (* 2.0 0.5)))"])
def test_linearise_keeps_the_family_and_makes_it_linear(text):
    """Parameters that only scale leave denominators: the closed form fits them exactly."""
    from jaxabs.pimachine._batched import _fit_linear, _linearise
    e = P(text).root.arg
    assert pm.param_degree(e) > 1
    lin = _linearise(e)
    assert pm.param_degree(lin) <= 1, lin
    X = _data(64)
    y = pm.numpy_eval(e, X)[0][:, 0]  # a member of the original family
    ctx = _ctx(X, y)
    loss, _, _ = _fit_linear(ctx, [lin])
    assert loss[0] < 1e-6 * np.abs(y).mean(), (lin, loss)  # float32 trace values


def test_nonlinear_children_dropped_by_the_cap_are_proposed_again():
    """A family cut by `max_nonlinear` is not marked seen: it can come back (and a linear
    representative replaces a nonlinear one)."""
    from jaxabs.pimachine._batched import _cap_nonlinear, _expand, _partition

    def _collect(ctx, frontier, seen, children):  # one iteration's proposals, as `expand`'s
        new, n_dup, _ = _expand(ctx, frontier, seen, ctx.cfg.max_children - len(children))
        lin, non = _partition(ctx, children + new)
        return lin, _cap_nonlinear(ctx, non, seen), n_dup
    X = _data(64)
    ctx = _ctx(X, X["x"], max_nonlinear=0)
    parent = P("(y (sin (* 2.0 x)))").root.arg  # its children are mostly nonlinear
    seen: dict = {}
    lin, non, _ = _collect(ctx, [parent], seen, [])
    assert not non
    ctx2 = _ctx(X, X["x"], max_nonlinear=10 ** 6)
    lin2, non2, _ = _collect(ctx2, [parent], seen, [])
    assert len(non2) > 0  # without the fix they were all "duplicates" of unevaluated ones
    assert not lin2       # the linear ones were kept the first time
    # a linear child whose key has only a nonlinear representative is taken
    key = pm.fast_key(P("(y (* 2.0 x))").root.arg)
    seen2 = {key: False}
    lin3, _, _ = _collect(ctx2, [None], seen2, [])
    assert any(c[1] == key for c in lin3) and seen2[key] is True


def test_matched_program_is_pruned_of_inert_parts():
    from jaxabs.pimachine._batched import _prune_matched, _stats
    X = _data(64)
    y = 2.0 * X["x"] * X["z"]
    ctx = _ctx(X, y)
    for text in ("(y (* (* 2.0 x) (+ 1e-9 z)))", "(y (* (* 2.0 x) (log (exp z))))"):
        e = P(text).root.arg
        out, loss = _prune_matched(ctx, e, 0.0)
        assert _stats(out)[3] == 5 and loss <= ctx.e_max, out


def test_deferred_nonlinear_fits_still_find_a_nonlinear_law():
    X = _data(seed=1)
    y = np.sin(1.3 * X["x"])
    cfg = pm.BatchedSearch(fit_points=64, top_k=4, defer_nonlinear=2)
    res = pm.regress(X, y, key=jax.random.key(1), functions=FNS, config=cfg, e_max=1e-3,
                     max_iterations=6)
    assert res.matched and res.history["nonlinear_fits"] > 0, res.program
    with pytest.raises(ValueError, match="defer_nonlinear"):
        pm.BatchedSearch(defer_nonlinear=-1)
