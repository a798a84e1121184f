"""Fuzzing (hypothesis) of the pi-machine's public entry points (issue 24).

Each test draws random types, shapes, dtypes and values and asserts one of two outcomes: a
clear error (`TypeError`/`ValueError` whose message names the function and an argument in
backticks and is bounded in length; `pm.ParseError` with a position), or a finite result of
the right shape (a parsed program prints and parses back). Examples per entry point
(`max_examples`): parse 120 | deep parse 30 | Trace 80 | Spec 80 | SearchConfig 60 |
execute 15 | induce (1 iteration) 12 | regress (1 iteration) 10.
"""

from __future__ import annotations

import math
from collections.abc import Hashable

import jax
import numpy as np
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st

from jaxabs import _validate as v
from jaxabs import pimachine as pm
from tests.reliability._strategies import arrays as _arrays

FAST = dict(deadline=None, derandomize=True,
            suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])

junk = st.one_of(
    st.integers(-10**12, 10**12), st.floats(allow_nan=True, allow_infinity=True),
    st.booleans(), st.none(), st.text(max_size=4), st.binary(max_size=3),
    st.complex_numbers(max_magnitude=1e3), st.lists(st.integers(-3, 5), max_size=3),
    st.just(np.float32(1.5)), st.just(np.int64(3)), st.just(np.array([1, 2])),
)
dtypes = st.sampled_from([np.float32, np.float64, np.int32, np.int64, np.bool_,
                          np.complex64, np.float16])
names = st.one_of(st.sampled_from(["x", "v", "cube-5-loc", "a b", "", "do", "let", "1.5",
                                   "sin", "x\x00", "(x", "é", "-2e3"]),
                  st.text(max_size=3), junk)
keys = names.filter(lambda n: isinstance(n, Hashable))  # usable as dict keys


def arrays(max_dims=2, max_side=5, min_side=0):
    return _arrays(dtypes, max_dims=max_dims, max_side=max_side, min_side=min_side)


def clear(e: BaseException, where: str) -> None:
    """`e` is a clear error: right type, names `where` and an argument, bounded."""
    assert isinstance(e, (TypeError, ValueError)), repr(e)
    msg = str(e)
    assert len(msg) <= v.MAX_MESSAGE + 20, len(msg)
    assert msg.startswith(where), (where, msg)
    assert "`" in msg, msg


def outcome(fn, where):
    try:
        return fn()
    except (TypeError, ValueError) as e:
        clear(e, where)
        return None


# ----------------------------------------------------------------------------- parse
tokens = st.sampled_from(["(", ")", "[", "]", "accel", "x", "v", "do", "let", "+", "*", "sin",
                          "pi", "1.5", "-2", "1e40", "nan", "inf", " ", "\n", "\x00", "é",
                          "(accel x)", "(+ x 1.0)", "[1 2]"])


@settings(max_examples=120, **FAST)
@given(parts=st.lists(tokens, max_size=25))
def test_parse_random_text(parts):
    text = " ".join(parts)
    try:
        prog = pm.parse(text)
    except pm.ParseError as e:
        assert len(str(e)) <= v.MAX_MESSAGE + 20 and "position" in str(e)
        return
    assert isinstance(prog, pm.Program)
    assert pm.parse(str(prog)) == prog and hash(pm.parse(str(prog))) == hash(prog)
    assert math.isfinite(prog.complexity()) and prog.depth <= pm.MAX_DEPTH


@settings(max_examples=30, **FAST)
@given(depth=st.integers(0, 3 * pm.MAX_DEPTH), fn=st.sampled_from(["sin", "+"]))
def test_parse_deep(depth, fn):
    arg = " 1.0" if fn == "+" else ""
    text = "(accel " + f"({fn} " * depth + "x" + f"{arg})" * depth + ")"
    try:
        prog = pm.parse(text)
    except pm.ParseError as e:
        assert depth + 1 > pm.MAX_DEPTH and "MAX_DEPTH" in str(e)
        assert len(str(e)) <= v.MAX_MESSAGE + 20
        return
    assert prog.depth == depth and pm.parse(str(prog)) == prog
    assert prog.complexity() == 10.0 * depth + 5.0 * (depth if fn == "+" else 0) + 1.0


# ----------------------------------------------------------------------------- Trace
@settings(max_examples=80, **FAST)
@given(name=keys, x=arrays(), act=names, n_act=st.integers(0, 6), thetas=arrays())
def test_trace(name, x, act, n_act, thetas):
    tr = outcome(lambda: pm.Trace({name: x}, [act] * n_act, thetas), "pm.Trace")
    if tr is None:
        return
    (arr,) = tr.variables.values()
    assert arr.ndim == 2 and arr.shape[1] >= 1 and arr.shape[0] >= n_act >= 1
    assert tr.thetas.shape[0] == n_act and np.isfinite(tr.thetas).all()
    assert np.isfinite(arr).all() and arr.dtype == np.float32
    text = f"({act} {name})"
    assert pm.parse(text) == pm.Program(pm.Action(act, pm.Var(name)))  # names print back


# ----------------------------------------------------------------------------- Spec
@settings(max_examples=80, **FAST)
@given(act=keys, dim=st.one_of(st.integers(-1, 3), junk), field=st.sampled_from(
    ["e_max", "d_max", "loss_weight", "mode", "action_error", "length_error",
     "complexity_weights"]), value=st.one_of(junk, st.tuples(junk, junk, junk)))
def test_spec(act, dim, field, value):
    spec = outcome(lambda: pm.Spec(actions={act: dim}, **{field: value}), "pm.Spec")
    if spec is None:
        return
    assert isinstance(spec.actions[act], int) and spec.actions[act] >= 1
    for f in ("e_max", "d_max", "loss_weight"):
        x = getattr(spec, f)
        assert x is None or (math.isfinite(x) and x > 0)
    assert len(spec.complexity_weights) == 3
    assert all(math.isfinite(w) and w >= 0 for w in spec.complexity_weights)


@settings(max_examples=60, **FAST)
@given(field=st.sampled_from(["restarts", "steps", "learning_rate", "inherited_lr",
                              "max_size", "batch_size", "snap_fraction", "k_best", "reuse",
                              "abstraction"]), value=junk)
def test_search_config(field, value):
    cfg = outcome(lambda: pm.SearchConfig(**{field: value}), "pm.SearchConfig")
    if cfg is not None:
        x = getattr(cfg, field)
        assert x is None or isinstance(x, (bool, int, float)) and math.isfinite(x)


# ----------------------------------------------------------------------------- execute
@settings(max_examples=15, **FAST)
@given(T=st.just(5), scale=st.floats(-1e3, 1e3), bad=st.one_of(st.none(), junk),
       which=st.sampled_from(["program", "trace", "spec", None]))
def test_execute(T, scale, bad, which):
    x = np.linspace(-1.0, 1.0, T, dtype=np.float32) * np.float32(scale)
    args = dict(program=pm.parse("(accel (* 2.0 x))"),
                trace=pm.Trace({"x": x}, ["accel"] * T, np.zeros(T)),
                spec=pm.Spec(actions={"accel": 1}))
    if which is not None:
        args[which] = bad
    out = outcome(lambda: pm.execute(args["program"], args["trace"], args["spec"]), "execute")
    if out is not None:
        acts, th = out
        assert acts == ["accel"] * T and th.shape == (T, 1) and np.isfinite(th).all()
        np.testing.assert_allclose(th[:, 0], 2.0 * x, rtol=1e-6, atol=1e-6)


# ----------------------------------------------------------------------------- induce
_T = 8
_X = np.linspace(-1.0, 1.0, _T, dtype=np.float32)
_TRACE = pm.Trace({"x": _X}, ["accel"] * _T, -3.0 * _X)


@settings(max_examples=12, **FAST)
@given(arg=st.sampled_from(["key", "max_iterations", "max_seconds", "e_max", "config",
                            "checkpoint_every", None]), value=junk)
@example(arg=None, value=None)
def test_induce(arg, value):
    kw = dict(key=jax.random.key(0), max_iterations=1,
              config=pm.SearchConfig(restarts=1, steps=5, batch_size=8))
    spec_kw = {}
    if arg == "e_max":
        spec_kw["e_max"] = value
    elif arg is not None:
        kw[arg] = value
    where = "pm.Spec" if arg == "e_max" else "induce"
    res = outcome(lambda: pm.induce(_TRACE, pm.Spec(actions={"accel": 1}, **spec_kw), **kw),
                  where)
    if res is not None:
        assert isinstance(res.program, pm.Program) and math.isfinite(res.loss)
        assert not res.matched or res.loss / _T <= res.e_max * (1 + 1e-5)


@settings(max_examples=10, **FAST)
@given(X=st.one_of(arrays(max_side=4), st.dictionaries(keys, arrays(max_side=4),
                                                       max_size=2)),
       y=arrays(max_side=4), e_max=st.one_of(st.none(), junk))
@example(X={"x": np.linspace(1.0, 2.0, 6)}, y=np.linspace(1.0, 2.0, 6) * 2.0, e_max=None)
def test_regress(X, y, e_max):
    res = outcome(lambda: pm.regress(X, y, key=jax.random.key(0), e_max=e_max,
                                     max_iterations=1), "pm.regress")
    if res is not None:
        assert isinstance(res.program, pm.Program) and math.isfinite(res.loss)
        assert not res.matched or res.loss <= res.e_max * (1 + 1e-5)
        assert pm.parse(str(res.program), functions=pm.SR_FUNCTIONS) == res.program
