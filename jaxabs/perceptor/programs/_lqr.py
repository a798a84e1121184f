"""The thesis's LQR task program (eq. 47-50) as a host program and in pure JAX.

Letters: B batch, N state dimension, M input dimension.

`lqr_gain(A, B, Q, R)` solves the continuous algebraic Riccati equation with
scipy and returns the gain `K` of the control law `u = -K sigma` (eq. 49). The
program (eq. 50) maps perceived symbols `sigma [B, 4]` to gym's discrete
action: 1 (push right) if `-K sigma > 0`, else 0.

References: thesis sec. 4.5.1.1-4.5.1.2, eq. 47-50.
"""

from __future__ import annotations

from collections.abc import Callable

import jax
import jax.numpy as jnp
import numpy as np
import scipy.linalg

from jaxabs._host_program import HostProgram, host_program
from jaxabs.perceptor.envs._dynamics import GYM_PARAMS, CartPoleParams

__all__ = ["THESIS_K", "cartpole_linearisation", "lqr", "lqr_force_jax", "lqr_gain", "lqr_jax"]

THESIS_K = np.array([-1.0, -2.25, -30.74, -7.07], np.float32)
"""The thesis's gain (sec. 4.5.1.2; python-control on eq. 47-48 with Q = I_4, R = 1)."""


def cartpole_linearisation(params: CartPoleParams = GYM_PARAMS) -> tuple[np.ndarray, np.ndarray]:
    """The thesis's linearised cart-pole (eq. 47-48) around the upright equilibrium.

    With `m` the pole mass, `M` pole + cart mass, `l` the half-length, `I = m l^2 / 12`
    and `L = (I + m l^2) / (m l)` (the thesis prints `(l + m^2) / (m l)`, a typo: only
    this `L`, with `B[1] = 1 / (M - m l / L)`, reproduces its gain), and the state
    `[x, x_dot, theta, theta_dot]` in gym's signs, so that
    `lqr_gain(A, B, np.eye(4), 1.0)` gives the thesis's `K = [-1, -2.25, -30.7, -7.07]`
    (30.72 with g = 9.81; the thesis reports 30.74).

    Args:
        params: gym's constants.

    Returns:
        `(A [4, 4], B [4, 1])` float64; the input is the force on the cart.
    """
    g, m, hl = params.gravity, params.masspole, params.length
    big_m = params.masspole + params.masscart
    inertia = m * hl**2 / 12.0
    big_l = (inertia + m * hl**2) / (m * hl)
    a = np.zeros((4, 4))
    a[0, 1] = a[2, 3] = 1.0
    a[1, 2] = -g * m * hl / (big_l * big_m - m * hl)
    a[3, 2] = g / (big_l - m * hl / big_m)
    b = np.array([[0.0], [1.0 / (big_m - m * hl / big_l)], [0.0],
                  [-1.0 / (big_m * big_l - m * hl)]])
    return a, b


def lqr_gain(a, b, q, r) -> np.ndarray:
    """Infinite-horizon continuous LQR gain (eq. 49) through scipy's CARE solver.

    Args:
        a: `[N, N]` system matrix.
        b: `[N, M]` input matrix.
        q: `[N, N]` state cost (symmetric positive semi-definite).
        r: `[M, M]` input cost (symmetric positive definite); a scalar is allowed for M = 1.

    Returns:
        `K [M, N]` float64 such that `u = -K x` minimises `int x'Qx + u'Ru dt`.
    """
    a, b, q = (np.atleast_2d(np.asarray(v, np.float64)) for v in (a, b, q))
    r = np.atleast_2d(np.asarray(r, np.float64))
    n = a.shape[0]
    if a.shape != (n, n):
        raise ValueError(f"lqr_gain: `a` must be square, got shape {a.shape}.")
    if b.ndim != 2 or b.shape[0] != n:
        raise ValueError(f"lqr_gain: `b` must be [{n}, M], got shape {b.shape}.")
    if q.shape != (n, n):
        raise ValueError(f"lqr_gain: `q` must be [{n}, {n}], got shape {q.shape}.")
    if r.shape != (b.shape[1], b.shape[1]):
        raise ValueError(f"lqr_gain: `r` must be [{b.shape[1]}, {b.shape[1]}], got {r.shape}.")
    p = scipy.linalg.solve_continuous_are(a, b, q, r)
    return np.linalg.solve(r, b.T @ p)


def _check_gain(k) -> np.ndarray:
    k = np.asarray(k, np.float32).reshape(-1)
    if k.ndim != 1 or k.size == 0:
        raise ValueError(f"lqr: `K` must be a non-empty vector [N], got shape {np.shape(k)}.")
    return k


def lqr(k=THESIS_K, *, name: str = "lqr") -> HostProgram:
    """The LQR program of eq. 50 as a black-box host program.

    Args:
        k: gain `K [N]` (default: the thesis's `[-1, -2.25, -30.74, -7.07]`).
        name: program name in error messages.

    Returns:
        A `HostProgram` mapping `symbols [B, N]` to int32 actions `[B]`:
        1 if `-K sigma > 0` else 0. One host call per time step for the whole batch;
        its inputs are under `stop_gradient`.

    Example:
        >>> prog = lqr()
        >>> jax.jit(prog)(jnp.array([[0.0, 0.0, 0.1, 0.0]])).tolist()
        [1]
    """
    k = _check_gain(k)

    def program(symbols: np.ndarray) -> np.ndarray:
        symbols = np.asarray(symbols, np.float32)
        if symbols.shape[-1] != k.size:
            raise ValueError(f"lqr: symbols have {symbols.shape[-1]} dims, K has {k.size}.")
        return (symbols @ -k > 0).astype(np.int32)

    return host_program(program, (), jnp.int32, name=name)


def lqr_jax(k=THESIS_K) -> Callable[[jax.Array], jax.Array]:
    """Pure-JAX twin of `lqr`: the same map `symbols [B, N] -> actions [B]` (int32), no callback.

    Example:
        >>> lqr_jax()(jnp.array([[0.0, 0.0, -0.1, 0.0]])).tolist()
        [0]
    """
    k = jnp.asarray(_check_gain(k))

    def program(symbols: jax.Array) -> jax.Array:
        symbols = jax.lax.stop_gradient(jnp.asarray(symbols, jnp.float32))
        if symbols.shape[-1] != k.shape[0]:
            raise ValueError(f"lqr_jax: symbols have {symbols.shape[-1]} dims, K has "
                             f"{k.shape[0]}.")
        return (symbols @ -k > 0).astype(jnp.int32)

    return program


def lqr_force_jax(k=THESIS_K) -> Callable[[jax.Array], jax.Array]:
    """The LQR control law itself, `u = -K sigma` (float32 force `[B]`), in pure JAX.

    Unlike eq. 50's `sign(-K sigma)`, the force depends on each symbol's value, so the
    reward constrains all of them (for `pc.envs.CartPoleTwin(force="continuous")`).

    Example:
        >>> lqr_force_jax()(jnp.array([[0.0, 0.0, 0.1, 0.0]])).round(3).tolist()
        [3.074]
    """
    k = jnp.asarray(_check_gain(k))

    def program(symbols: jax.Array) -> jax.Array:
        symbols = jax.lax.stop_gradient(jnp.asarray(symbols, jnp.float32))
        return symbols @ -k

    return program
