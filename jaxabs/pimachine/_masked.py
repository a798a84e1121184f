"""Constant fitting on the masked interpreter: out-of-domain points never feed the fit.

Both fitters run the tape interpreter with its validity channel (`run_tape(...,
validity=True)`: each function instruction ANDs its `Function.domain` and the finiteness of
its value into a per-time-step flag) and use the flag as a mask: flagged points get weight 0
in the fit and a fixed penalty in the loss (so a program cannot "fit" by leaving the domain).

Two constant fitters, both vmapped over candidates in one jitted call:
- `basis_values`: for programs linear in their parameters, out(p) = phi_0 + sum_j p_j phi_j;
  evaluates phi_0..phi_P (P + 1 forward passes, no gradients). The closed-form least-squares
  solve is done by the caller (float64 on the host).
- `levenberg_marquardt`: for programs nonlinear in their parameters: a fixed number of
  damped Gauss-Newton steps with forward-mode Jacobians (P forward passes per step), on the
  masked squared residuals, with per-step accept/reject of the damping.

Letters: B candidates, K statements (1 here), N tape, S stack, P parameter slots, V variable
leaves, Tt time steps, W width.

References: thesis sec. 5.4.1 (program optimisation), eq. 55 (loss).
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp

from jaxabs.pimachine._functions import FunctionSet
from jaxabs.pimachine._interpreter import EvalConfig, run_tape
from jaxabs.pimachine._tape import Tape

__all__ = ["basis_values", "levenberg_marquardt", "LMConfig"]


def _basis_one(tape, vvals, functions, S, P, W):
    eye = jnp.concatenate([jnp.zeros((1, P)), jnp.eye(P)], 0)          # [P + 1, P]
    ptab = jnp.zeros((P + 1, P, W)).at[:, :, 0].set(eye)

    def one(pt):
        out, ok = run_tape(tape, pt, vvals, EvalConfig(functions, S), validity=True)
        return out[0], ok[0]
    out, ok = jax.vmap(one)(ptab)                                       # [P+1, Tt, W]
    phi = jnp.concatenate([out[:1], out[1:] - out[:1]], 0)
    return phi, jnp.all(ok, 0)


def _basis(tape: Tape, vvals, functions, S):
    P, W = tape.pdim.shape[-1], vvals.shape[-1]
    return jax.vmap(lambda t, v: _basis_one(t, v, functions, S, P, W))(tape, vvals)


basis_values = jax.jit(_basis, static_argnames=("functions", "S"))
basis_values.__doc__ = """Basis functions of candidates linear in their (scalar) parameters.

Args:
  tape: `Tape` with a leading B axis; vvals: `[B, 1, V, Tt, W]` variable-leaf values.
  functions, S: static function table and stack depth.

Returns:
  `(phi [B, P + 1, Tt, W], ok [B, Tt] bool)`: phi_0 = out(0), phi_j = out(e_j) - out(0) with
  e_j the unit value of slot j (lane 0); `ok` the validity mask (all passes valid).
"""


@dataclasses.dataclass(frozen=True)
class LMConfig:
    """Static settings of `levenberg_marquardt`."""

    functions: FunctionSet
    S: int
    steps: int = 20
    init_damping: float = 1e-2


def _lm_one(tape, params0, vvals, target, weight, cfg: LMConfig):
    P, W = params0.shape
    active = (tape.pdim > 0).astype(jnp.float32)                      # [P]

    def resid(p):
        full = jnp.zeros((P, W)).at[:, 0].set(p)
        out, ok = run_tape(tape, full, vvals, EvalConfig(cfg.functions, cfg.S), validity=True)
        return out[0, :, 0] - target, ok[0]

    def sse(p):
        r, ok = resid(p)
        w = weight * ok
        return jnp.sum(w * jnp.where(ok, r, 0.0) ** 2)

    def step(carry, _):
        p, lam, cur = carry
        r, ok = resid(p)
        w = weight * ok
        r = jnp.where(ok, r, 0.0)
        J = jax.jacfwd(lambda q: resid(q)[0])(p)                         # [Tt, P]
        J = jnp.where(ok[:, None], J, 0.0) * active[None, :]
        H = (J * w[:, None]).T @ J
        g = (J * w[:, None]).T @ r
        dH = jnp.diag(H)
        A = H + lam * jnp.diag(dH + 1e-6 * (1.0 + jnp.max(dH))) + jnp.diag(1.0 - active)
        delta = -jnp.linalg.solve(A, g) * active
        delta = jnp.where(jnp.all(jnp.isfinite(delta)), delta, 0.0)
        p_new = p + delta
        new = sse(p_new)
        better = jnp.isfinite(new) & (new < cur)
        p = jnp.where(better, p_new, p)
        lam = jnp.where(better, lam * 0.3, lam * 4.0)
        return (p, lam, jnp.where(better, new, cur)), None

    p0 = params0[:, 0]
    (p, _, cur), _ = jax.lax.scan(step, (p0, jnp.asarray(cfg.init_damping), sse(p0)),
                                  None, length=cfg.steps)
    return jnp.zeros((P, W)).at[:, 0].set(p), cur


def _lm(tape: Tape, params0, vvals, target, weight, cfg: LMConfig):
    return jax.vmap(_lm_one, in_axes=(0, 0, 0, None, None, None))(tape, params0, vvals,
                                                                   target, weight, cfg)


levenberg_marquardt = jax.jit(_lm, static_argnames=("cfg",))
levenberg_marquardt.__doc__ = """Fits scalar parameters of B candidates by Levenberg-Marquardt.

Args:
  tape: `Tape` [B, ...]; params0: `[B, P, W]` initial values (lane 0 used); vvals:
  `[B, 1, V, Tt, W]`; target: `[Tt]`; weight: `[Tt]` float point weights; cfg: `LMConfig`.

Returns:
  `(params [B, P, W], sse [B])`: fitted parameters and the masked sum of squared residuals.
"""
