"""pm.to_jax: a per-step program as a pure JAX function, equal to pm.execute."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxabs import pimachine as pm
from jaxabs.testing import check_jit_vmap


def _trace(rng, names, dims, T=40):
    mem = {n: rng.normal(size=(T, d)).astype(np.float32) for n, d in zip(names, dims, strict=True)}
    return pm.Trace(mem, ["a"] * T, np.zeros((T, 1), np.float32)), mem


def test_induced_linear_law_equals_execute():
    rng = np.random.default_rng(0)
    x, v = rng.normal(size=(2, 60)).astype(np.float32)
    tr = pm.Trace({"x": x, "v": v}, ["accel"] * 60, -4.0 * x + 0.5 * v)
    res = pm.induce(tr, pm.Spec(actions={"accel": 1}), key=jax.random.key(0),
                    search=pm.BatchedSearch(), max_iterations=20)
    fn = pm.to_jax(res.program, ["v", "x"])  # columns in another order than the trace's
    out = fn(jnp.stack([v, x], -1))
    _, th = pm.execute(res.program, tr)
    assert out.shape == (60,)
    np.testing.assert_allclose(np.asarray(out), th[:, 0], rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(np.asarray(out), -4.0 * x + 0.5 * v, rtol=1e-3, atol=1e-3)
    g = jax.grad(lambda s: fn(s).sum())(jnp.ones((3, 2)))  # d/dv = 0.5, d/dx = -4
    np.testing.assert_allclose(np.asarray(g), [[0.5, -4.0]] * 3, rtol=1e-3)


@pytest.mark.parametrize("text,dims", [  # every built-in, protected domains, vectors, `let`
    ("(a (+ (* 2.0 (sin x)) (+ (/ y 0.0) (- (log x) (* (cos y) (sqrt y))))))",
     {"x": 1, "y": 1}),
    ("(let [k [0.5 0.25 -1.0]] (a (+ (* k (cube x)) (+ (mul (exp p) k) (* (pi) "
     "(square (- p [1.0 2.0 3.0])))))))", {"x": 1, "p": 3}),
])
def test_equals_execute_on_the_same_memory(text, dims):
    rng = np.random.default_rng(1)
    tr, mem = _trace(rng, list(dims), list(dims.values()))
    prog = pm.parse(text)
    _, th = pm.execute(prog, tr)
    fn = pm.to_jax(prog, dims)
    out = np.asarray(fn(jnp.concatenate([jnp.asarray(mem[n]) for n in dims], -1)))
    np.testing.assert_allclose(out.reshape(th.shape), th, rtol=1e-5, atol=1e-6)


def test_jit_vmap_and_one_trace():
    prog = pm.parse("(move (+ (* x [-2.0 1.0]) (mul v [0.5 1.0])))")
    fn = pm.to_jax(prog, {"x": 1, "v": 2})
    rng = np.random.default_rng(2)
    args = [(jnp.asarray(rng.normal(size=(5, 3)), jnp.float32),) for _ in range(3)]
    check_jit_vmap(fn, args)
    s = jnp.array([1.0, 2.0, -4.0])  # one symbol vector -> one action [D]
    np.testing.assert_allclose(np.asarray(fn(s)), [-1.0, -3.0], rtol=1e-6)
    assert fn.name == str(prog) and fn.variables == ("x", "v")


def test_unused_columns_are_ignored_and_ints_accepted():
    fn = pm.to_jax(pm.parse("(f (* 3.0 b))"), ["a", "b", "c"])
    assert fn(jnp.array([[7, 2, 9]])).tolist() == [6.0]


def test_errors():
    prog = pm.parse("(f (+ x y))")
    with pytest.raises(pm.ProgramTypeError, match=r"pm.to_jax: the program reads variable `y`"):
        pm.to_jax(prog, ["x"])
    with pytest.raises(pm.ProgramTypeError, match=r"pm.to_jax: .*`sin` is not allowed"):
        pm.to_jax(pm.parse("(f (sin x))"), ["x"], functions=pm.THESIS_FUNCTIONS)
    with pytest.raises(pm.ProgramTypeError, match=r"`\+` needs arguments of equal dimension"):
        pm.to_jax(prog, {"x": 1, "y": 2})
    with pytest.raises(ValueError, match=r"pm.to_jax: `program` must be a per-step program"):
        pm.to_jax(pm.parse("(do (f x) (f x))"), ["x"])
    with pytest.raises(TypeError, match=r"pm.to_jax: `program` must be a pm.Program"):
        pm.to_jax("(f x)", ["x"])
    with pytest.raises(TypeError, match=r"pm.to_jax: `variables` must be a sequence"):
        pm.to_jax(prog, "xy")
    with pytest.raises(ValueError, match=r"pm.to_jax: `variables` must be distinct names"):
        pm.to_jax(prog, ["x", "y", "x"])
    with pytest.raises(ValueError, match=r"`variables\['x'\]` must be a dimension >= 1"):
        pm.to_jax(prog, {"x": 0, "y": 1})
    fn = pm.to_jax(prog, ["x", "y"])
    with pytest.raises(ValueError, match=r"`symbols` must be an array \[B, 2\].*shape \(4, 3\)"):
        fn(jnp.zeros((4, 3)))
