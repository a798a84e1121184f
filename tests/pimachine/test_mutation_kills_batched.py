"""Known answers for two pieces of the batched search the search tests cannot see (issue 27):
the power-law seed's exponents and the Levenberg-Marquardt restarts' initial values."""

import copy

import jax
import numpy as np
import pytest

from jaxabs import pimachine as pm
from jaxabs.pimachine import _batched
from jaxabs.pimachine._dsl import Call, Param, Var


def _ctx(X, y, functions=pm.SR_FUNCTIONS, **cfg):
    n = len(y)
    trace = pm.Trace({k: np.asarray(v, np.float32) for k, v in X.items()}, ["y"] * n,
                     np.asarray(y, np.float32))
    spec = pm.Spec(actions={"y": 1}, functions=functions,
                   e_max=1e-4 * float(np.sqrt(np.mean(np.square(y)))))
    return _batched._Ctx(trace, spec, _batched.BatchedSearch(**cfg), jax.random.key(0),
                         pm.SearchConfig())


def _data(n=64):
    rng = np.random.default_rng(0)
    return {"x": rng.uniform(1, 5, n), "z": rng.uniform(1, 5, n)}


def _text(expr):
    """The seed with its new parameters shown as P (their values are fitted later)."""
    if isinstance(expr, Param):
        return "P"
    if isinstance(expr, Var):
        return expr.name
    return "(" + " ".join([expr.fn, *(_text(a) for a in expr.args)]) + ")"


@pytest.mark.parametrize("law,expected", [
    # exact power laws: least squares on log|y| recovers the exponents, rounded to halves
    (lambda x, z: 3.0 * x ** 2 / z, "(* P (/ (square x) z))"),
    (lambda x, z: 0.5 * x ** 1.5 * z ** 3, "(* P (* (* x (sqrt x)) (cube z)))"),
    (lambda x, z: 2.0 / x, "(/ P x)"),
    (lambda x, z: -4.0 * z / np.sqrt(x), "(* P (/ z (sqrt x)))"),   # y < 0 everywhere
    # an exponent off a half by 0.2 still rounds to it (exponent 2.2 -> 2, -0.3 -> -0.5)
    (lambda x, z: x ** 2.2 * z ** -0.3, "(* P (/ (square x) (sqrt z)))"),
])
def test_power_law_seed_has_the_exponents_of_the_law(law, expected):
    X = _data()
    (expr, _, _), = _batched._power_law_seeds(_ctx(X, law(X["x"], X["z"])))
    assert _text(expr) == expected


def test_power_law_seed_declines_what_it_cannot_express():
    X = _data()
    x, z = X["x"], X["z"]
    assert _batched._power_law_seeds(_ctx(X, x - 3.0)) == []          # y changes sign
    assert _batched._power_law_seeds(_ctx(X, 1.0 + 0.0 * x)) == []    # every exponent 0
    no_sqrt = ("+", "-", "*", "/", "square")
    assert _batched._power_law_seeds(_ctx(X, x ** 1.5, functions=no_sqrt)) == []
    assert _batched._power_law_seeds(_ctx(X, x / z, functions=("+", "-", "*"))) == []
    small = {"x": x[:3], "z": z[:3]}                                   # n < 4 fit points
    assert _batched._power_law_seeds(_ctx(small, small["x"] ** 2)) == []


def test_lm_restarts_start_new_parameters_at_one_then_normal_draws(monkeypatch):
    """`restarts`: new parameters from 1 (restart 0), then N(0, 1) draws of the context's
    rng; inherited parameters always from their value. The LM and the scoring are replaced
    by stand-ins that return the initial values, so the test reads them directly."""
    starts = {}

    def no_lm(tape, p0, mem, y, w, cfg):
        return p0, np.zeros(p0.shape[0], np.float32)

    def score(ctx, cap, encs, owner, params):
        starts["p"] = np.asarray(params)[:len(owner), :2, 0]
        return np.arange(len(owner), 0, -1, dtype=np.float64)  # the last restart is best

    monkeypatch.setattr(_batched, "levenberg_marquardt", no_lm)
    monkeypatch.setattr(_batched, "_score_params", score)
    X = _data()
    ctx = _ctx(X, X["x"], restarts=3, batch=4)
    rng = copy.deepcopy(ctx.rng)
    e = Call("+", (Param((2.5,)), Call("sin", (Call("*", (_batched._newp(), Var("x"))),))))
    loss, best_p, _ = _batched._fit_nonlinear(ctx, [e])
    draws = [rng.normal(), rng.normal()]
    expected = np.array([[2.5, 1.0], [2.5, draws[0]], [2.5, draws[1]]], np.float32)
    np.testing.assert_array_equal(starts["p"], expected)
    np.testing.assert_array_equal(best_p[0], expected[2].astype(np.float64))
    assert loss.tolist() == [1.0]
