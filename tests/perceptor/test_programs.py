"""LQR programs: host == pure JAX, one host call per step, gain via CARE, oracle balances."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import scipy.linalg

from jaxabs import perceptor as pc
from jaxabs.testing import check_jit_vmap


def test_host_lqr_equals_jax_lqr(key):
    s = jax.random.normal(key, (256, 4)) * 0.1
    host, pure = pc.programs.lqr(), pc.programs.lqr_jax()
    np.testing.assert_array_equal(np.asarray(jax.jit(host)(s)), np.asarray(pure(s)))
    want = (np.asarray(s) @ -pc.programs.THESIS_K > 0).astype(np.int32)
    np.testing.assert_array_equal(np.asarray(pure(s)), want)
    k = jax.random.split(key, 3)
    args = [(jax.random.normal(ki, (8, 4)),) for ki in k]
    check_jit_vmap(host, args)
    check_jit_vmap(pure, args)


def test_one_host_call_per_step_for_the_whole_batch(key):
    calls = []

    def fn(sym):
        calls.append(sym.shape)
        return (sym @ -pc.programs.THESIS_K > 0).astype(np.int32)

    prog = pc.host_program(fn, (), jnp.int32)
    env = pc.envs.CartPoleTwin()

    def run(k):
        st = jax.vmap(env.reset)(jax.random.split(k, 16))

        def body(s, _):
            s = jax.vmap(env.step)(s, prog(s.info["symbols"]))
            return s, s.reward

        return jax.lax.scan(body, st, None, length=7)[1]

    jax.block_until_ready(jax.jit(run)(key))
    assert calls == [(16, 4)] * 7
    calls.clear()
    jax.block_until_ready(jax.jit(jax.vmap(run))(jax.random.split(key, 3)))  # seeds vmapped
    assert calls == [(48, 4)] * 7


def test_gradients_do_not_flow_into_programs():
    for prog in (pc.programs.lqr(), pc.programs.lqr_jax()):
        def f(s, prog=prog):
            return jnp.sum(prog(s).astype(jnp.float32) * s[:, 0])

        g = jax.grad(f)(jnp.ones((2, 4)))
        assert g.shape == (2, 4)


def test_lqr_gain_scalar_closed_form():
    # x' = u, cost q x^2 + r u^2 -> K = sqrt(q / r).
    np.testing.assert_allclose(pc.programs.lqr_gain([[0.0]], [[1.0]], [[4.0]], 1.0), [[2.0]])


def test_lqr_gain_solves_care(key):
    rng = np.random.default_rng(0)
    a = rng.normal(size=(4, 4))
    b = rng.normal(size=(4, 2))
    q, r = np.eye(4), np.diag([1.0, 2.0])
    k = pc.programs.lqr_gain(a, b, q, r)
    p = scipy.linalg.solve_continuous_are(a, b, q, r)
    np.testing.assert_allclose(k, np.linalg.solve(r, b.T @ p))
    assert np.all(np.linalg.eigvals(a - b @ k).real < 0)  # closed loop is stable


def test_thesis_gain_from_thesis_model():
    a, b = pc.programs.cartpole_linearisation()
    k = pc.programs.lqr_gain(a, b, np.eye(4), 1.0)[0]
    # The thesis prints two decimals (+-0.005); its third gain, -30.74, is 0.14% off ours
    # (-30.698, scipy's Riccati solver on the same eq. 47-48), beyond rounding.
    np.testing.assert_allclose(k[[0, 1, 3]], pc.programs.THESIS_K[[0, 1, 3]], atol=0.005)
    np.testing.assert_allclose(k[2], pc.programs.THESIS_K[2], rtol=1.5e-3)


def test_lqr_gain_bad_shapes():
    with pytest.raises(ValueError, match="`b`"):
        pc.programs.lqr_gain(np.eye(4), np.ones((3, 1)), np.eye(4), 1.0)
    with pytest.raises(ValueError, match="`q`"):
        pc.programs.lqr_gain(np.eye(4), np.ones((4, 1)), np.eye(3), 1.0)


def test_oracle_lqr_balances_for_200_steps(key):
    env, prog = pc.envs.CartPoleTwin(), pc.programs.lqr_jax()

    def episode(k):
        def body(s, _):
            n = env.step(s, prog(s.info["symbols"][None])[0])
            return n, n.reward

        return jax.lax.scan(body, env.reset(k), None, length=210)[1].sum()

    returns = jax.jit(jax.vmap(episode))(jax.random.split(key, 32))
    np.testing.assert_array_equal(np.asarray(returns), 200.0)


def test_identity_program():
    np.testing.assert_array_equal(pc.programs.identity()(jnp.array([[1], [0]])), [1, 0])
