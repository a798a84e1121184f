"""The richer function set: values, gradients (finite differences), domains, user functions."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxabs import pimachine as pm
from jaxabs.pimachine._interpreter import (
    EvalConfig,
    evaluate,
    gather_vars,
    make_trace_arrays,
    run_tape,
)
from jaxabs.pimachine._tape import Capacity, Tape, encode

UNARY = {"sin": np.sin, "cos": np.cos, "exp": np.exp, "log": np.log, "sqrt": np.sqrt,
         "square": np.square, "cube": lambda x: x ** 3}
BINARY = {"/": np.divide, "mul": np.multiply}
T = 9


def _trace(x, z=None):
    vs = {"x": np.asarray(x, np.float32)}
    if z is not None:
        vs["z"] = np.asarray(z, np.float32)
    n = len(vs["x"])
    return pm.Trace(vs, ["y"] * n, np.zeros(n, np.float32))


def _prepare(prog, trace, functions):
    order = list(trace.variables)
    cap = Capacity(1, 8, 4, 4, 4, 1)
    enc = encode(prog, cap, functions=functions, var_index={n: i for i, n in enumerate(order)},
                 var_dims=trace.var_dims, action_index={"y": 0})
    tr = make_trace_arrays(trace, mode="per_step", K=1, W=1, var_order=order,
                           action_index={"y": 0}, d_max=1.0, e_max=1.0)
    tape = Tape(*[jnp.asarray(a) for a in enc.tape])
    return tape, jnp.asarray(enc.params), gather_vars(tr.mem, jnp.asarray(enc.vidx)), tr, cap


def _out_and_grad_impl(tape, params, vv, tr, cfg):
    def total(p):
        return jnp.sum(evaluate(tape, p, vv, tr, cfg).out)
    return evaluate(tape, params, vv, tr, cfg).out, jax.grad(total)(params)


_out_and_grad = jax.jit(_out_and_grad_impl, static_argnames=("cfg",))
_masked = jax.jit(lambda t, p, v, functions, S: run_tape(t, p, v, EvalConfig(functions, S),
                                                          validity=True),
                  static_argnames=("functions", "S"))


def _log_trace():
    x = np.linspace(1.0, 2.0, T)
    return pm.Trace({"log": x, "x": x}, ["y"] * T, 2.0 * x)


def test_function_sets_are_values():
    assert set(pm.THESIS_FUNCTIONS) == {"+", "-", "*"}
    assert set(pm.SR_FUNCTIONS) < set(pm.EXTENDED_FUNCTIONS) == set(pm.FUNCTIONS)
    assert pm.Spec(actions={"y": 1}).functions == pm.THESIS_FUNCTIONS
    # equal sets are equal values with equal hashes (compiles and checkpoints key on them)
    a = pm.function_set("+", "sin")
    assert a == pm.THESIS_FUNCTIONS.only(["+"]).extend("sin") and hash(a) == hash(
        pm.function_set("+", "sin"))
    assert a != pm.function_set("sin", "+")  # order is the opcode table
    assert pm.Spec(actions={"y": 1}, functions=("+", "sin")).functions == a
    with pytest.raises(AttributeError, match="immutable"):
        a._fns = ()
    with pytest.raises(pm.ParseError, match="unknown function 'sin'"):
        pm.parse("(y (sin x))", functions=pm.THESIS_FUNCTIONS)
    with pytest.raises(ValueError, match="Spec: `functions`: function_set: unknown function"):
        pm.Spec(actions={"y": 1}, functions=("+", "softplus"))


def test_call_order_never_changes_a_result():
    """A variable named `log` is a variable wherever it is not called, before and after
    anything else runs (there is no registry for a call to change)."""
    prog = pm.parse("(y (* 2.0 log))")
    before = pm.execute(prog, _log_trace())[1]
    with pytest.warns(DeprecationWarning, match="changes nothing"):
        assert pm.enable_extended_functions() is pm.EXTENDED_FUNCTIONS
    pm.define_function("log2", jnp.log2, 1)
    pm.regress({"x": np.linspace(1.0, 2.0, 16)}, 3.0 * np.linspace(1.0, 2.0, 16),
               key=jax.random.key(0), max_iterations=1)
    after = pm.execute(pm.parse("(y (* 2.0 log))"), _log_trace())[1]
    np.testing.assert_array_equal(before, after)
    np.testing.assert_allclose(after[:, 0], 2.0 * np.linspace(1.0, 2.0, T), rtol=1e-6)
    assert str(pm.parse("(y (+ log (log x)))")) == "(y (+ log (log x)))"
    assert "log2" not in pm.FUNCTIONS


@pytest.mark.parametrize("name", sorted(UNARY))
def test_unary_values_match_numpy(name):
    x = np.linspace(0.3, 2.7, T)
    prog = pm.parse(f"(y ({name} x))")
    _, th = pm.execute(prog, _trace(x))
    np.testing.assert_allclose(th[:, 0], UNARY[name](x), rtol=2e-6)
    assert str(prog) == f"(y ({name} x))"


def test_binary_and_constant_values():
    x, z = np.linspace(-2, 2, T), np.linspace(0.5, 3, T)
    tr = _trace(x, z)
    np.testing.assert_allclose(pm.execute(pm.parse("(y (/ x z))"), tr)[1][:, 0], x / z,
                               rtol=1e-6)
    np.testing.assert_allclose(pm.execute(pm.parse("(y (mul x z))"), tr)[1][:, 0], x * z,
                               rtol=1e-6)
    prog = pm.parse("(y (* (pi) x))")
    assert prog.depth == 1 and str(prog) == "(y (* (pi) x))"
    np.testing.assert_allclose(pm.execute(prog, tr)[1][:, 0], np.pi * x, rtol=1e-6)
    # the constant is not a parameter: nothing to optimise
    assert prog.num_params == 0


def test_type_rules():
    dims = {"a": 2, "b": 2, "s": 1, "c": 3}
    acts = {"y": 2}
    pm.parse("(y (/ a s))").check(dims, acts)        # vector / scalar
    pm.parse("(y (sin (mul a b)))").check(dims, acts)
    with pytest.raises(pm.ProgramTypeError, match=r"`mul` needs arguments of equal dim"):
        pm.parse("(y (mul a s))").check(dims, acts)
    with pytest.raises(pm.ProgramTypeError, match=r"in `\(/ a c\)`"):
        pm.parse("(y (/ a c))").check(dims, acts)
    with pytest.raises(pm.ProgramTypeError, match="dimension 1"):
        pm.parse("(y (exp (pi)))").check(dims, acts)


def test_vector_divide_by_scalar():
    a = np.stack([np.linspace(1, 2, T), np.linspace(-1, 1, T)], 1)
    s = np.linspace(0.5, 2.0, T)
    tr = pm.Trace({"a": a, "s": s}, ["y"] * T, np.zeros((T, 2)))
    _, th = pm.execute(pm.parse("(y (/ a s))"), tr)
    np.testing.assert_allclose(th, a / s[:, None], rtol=1e-6)


@pytest.mark.parametrize("name", sorted(UNARY) + ["/"])
def test_gradients_match_finite_differences(name):
    """d/dp of sum_t f(p * x_t) (or (p x) / z) through the interpreter vs float64 FD."""
    x = np.linspace(0.4, 1.6, T)
    z = np.linspace(0.7, 1.9, T)
    text = "(y (/ (* 0.8 x) z))" if name == "/" else f"(y ({name} (* 0.8 x)))"
    prog = pm.parse(text)
    tape, params, vv, tr, cap = _prepare(prog, _trace(x, z), pm.SR_FUNCTIONS)
    _, g = _out_and_grad(tape, params, vv, tr, EvalConfig(pm.SR_FUNCTIONS, cap.S))
    g = float(g[0, 0])
    fn = (lambda p: np.sum(p * x / z)) if name == "/" else (lambda p: np.sum(UNARY[name](p * x)))
    h = 1e-6
    fd = (fn(0.8 + h) - fn(0.8 - h)) / (2 * h)
    np.testing.assert_allclose(g, fd, rtol=2e-4)


def test_out_of_domain_is_finite_and_flagged():
    """Values and gradients stay finite outside every domain, also through unselected
    branches of the interpreter (log(0) in a branch not taken must not poison the grad)."""
    x = np.array([-2.0, -1e-9, 0.0, 1e-9, 0.5, 50.0, 100.0, 3.0, -0.5], np.float32)
    tr = _trace(x, x)
    for text, bad in [("(y (log (* 1.0 x)))", x <= 0), ("(y (sqrt (* 1.0 x)))", x < 0),
                      ("(y (/ 1.0 (* 1.0 x)))", np.abs(x) <= 1e-6),
                      ("(y (exp (* 1.0 x)))", x > 30), ("(y (* 1.0 x))", np.zeros(T, bool))]:
        prog = pm.parse(text)
        tape, params, vv, trr, cap = _prepare(prog, tr, pm.SR_FUNCTIONS)
        out, g = _out_and_grad(tape, params, vv, trr, EvalConfig(pm.SR_FUNCTIONS, cap.S))
        assert np.all(np.isfinite(np.asarray(out))) and np.all(np.isfinite(np.asarray(g))), text
        _, ok = _masked(tape, params, vv, pm.SR_FUNCTIONS, cap.S)
        np.testing.assert_array_equal(~np.asarray(ok[0]), bad, err_msg=text)
        np.testing.assert_array_equal(pm.domain_mask(prog, tr), ~bad, err_msg=text)
        # the protected value is 0
        assert np.all(np.asarray(out)[0, bad, 0] == 0.0) or "exp" in text


def test_domain_report_message():
    x = np.linspace(-1, 1, 10)
    rep = pm.domain_report(pm.parse("(y (+ (log x) (sqrt x)))"), _trace(x))
    assert not rep.ok and rep.invalid_steps == 5 and rep.total == 10
    assert rep.violations == {"log": 5, "sqrt": 5}
    assert "`log` is outside its domain at 5 of 10 steps" in rep.message
    assert pm.domain_report(pm.parse("(y (sin x))"), _trace(x)).ok


def test_user_functions():
    f = pm.define_function("softplus", jax.nn.softplus, 1,
                           numpy_fn=lambda x: np.log1p(np.exp(x)))
    fs = pm.THESIS_FUNCTIONS.extend(f)
    assert fs["softplus"] is f and "softplus" not in pm.FUNCTIONS
    x = np.linspace(-2, 2, T)
    prog = pm.parse("(y (softplus (* 2.0 x)))", functions=fs)
    np.testing.assert_allclose(pm.execute(prog, _trace(x), functions=fs)[1][:, 0],
                               np.log1p(np.exp(2 * x)), rtol=1e-5)
    with pytest.raises(pm.ProgramTypeError, match="`softplus` is not allowed"):
        pm.execute(prog, _trace(x))
    # a custom function with a domain: protected and flagged like the built-ins
    recip = pm.define_function("recip", lambda v: 1.0 / v, 1,
                               domain=lambda v: jnp.abs(v) > 1e-3)
    fr = pm.function_set("*", recip)
    xr = np.array([-1.0, 0.0, 2.0, 4.0, 1e-4, 1.0, 3.0, 5.0, 0.5], np.float32)
    tr = _trace(xr)
    prog = pm.parse("(y (recip (* 1.0 x)))", functions=fr)
    th = pm.execute(prog, tr, functions=fr)[1][:, 0]
    bad = np.abs(xr) <= 1e-3
    np.testing.assert_allclose(th[~bad], 1 / xr[~bad], rtol=1e-6)
    assert np.all(th[bad] == 0.0)
    np.testing.assert_array_equal(pm.domain_mask(prog, tr, fr), ~bad)
    tape, params, vv, trr, cap = _prepare(prog, tr, fr)
    _, g = _out_and_grad(tape, params, vv, trr, EvalConfig(fr, cap.S))
    assert np.all(np.isfinite(np.asarray(g)))
    # a named constant
    g0 = pm.define_constant("g0", 9.81)
    fg = pm.THESIS_FUNCTIONS.extend(g0)
    np.testing.assert_allclose(
        pm.execute(pm.parse("(y (* (g0) x))", functions=fg), tr, functions=fg)[1][:, 0],
        9.81 * xr, rtol=1e-6)


def test_construction_errors():
    with pytest.raises(ValueError, match="two different functions are named 'sin'"):
        pm.EXTENDED_FUNCTIONS.extend(pm.define_function("sin", jnp.cos, 1))
    with pytest.raises(ValueError, match="not a valid function name"):
        pm.define_function("do", jnp.cos, 1)
    with pytest.raises(ValueError, match="arity"):
        pm.define_function("f3", jnp.sin, 3)
    with pytest.raises(TypeError, match="callable"):
        pm.define_function("nope", 3.0, 1)
    with pytest.raises(ValueError, match="type_rule"):
        pm.define_function("nope", jnp.add, 2, type_rule="weird")
    with pytest.raises(ValueError, match="finite"):
        pm.define_constant("bad", float("inf"))
