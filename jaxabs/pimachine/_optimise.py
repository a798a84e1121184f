"""Vmapped program optimisation: AdaGrad on parameters, snapping of symbolic variables.

All candidates of an expansion (times restarts) are optimised in one jitted call: a `vmap`
over candidates of a `lax.scan` over AdaGrad steps. Variable leaves are replaced by temporary
parameters initialised at the variable's values; after each step each one snaps to the
nearest memory variable of the same dimension (brute-force nearest neighbour over the M
memory variables, summed over the statement's time steps), and a switch resets the AdaGrad
accumulators of that candidate (thesis sec. 5.4.2, Fig. 40). After `snap_steps` the
variables are fixed and only parameters move.

Letters as in `_interpreter`: B candidates, K statements, V variable leaves, P parameter
slots, M memory variables, Tt steps per statement, W width.

Compiles once per (Capacity, B, Tt, M, OptConfig); `trace_count()` counts traces.
"""

from __future__ import annotations

import dataclasses
from typing import NamedTuple

import jax
import jax.numpy as jnp
import optax

from jaxabs.pimachine._interpreter import EvalConfig, TraceArrays, evaluate, gather_vars
from jaxabs.pimachine._tape import Tape

__all__ = ["OptConfig", "OptResult", "optimise", "trace_count", "snap"]

_TRACES = [0]


def trace_count() -> int:
    """How many times the optimiser has been traced (compiled) in this process."""
    return _TRACES[0]


@dataclasses.dataclass(frozen=True)
class OptConfig:
    """Static optimisation settings.

    Attributes:
      eval: the interpreter's and the loss's settings.
      steps: AdaGrad steps; the learning rate decays from `learning_rate` by
        `final_lr_factor` over them (new parameters; inherited ones are scaled by
        `inherited_lr`).
      snap_steps: the first steps, in which variable leaves are free temporary parameters
        (moving at `var_lr` times the rate) snapped to the nearest memory variable.
    """

    eval: EvalConfig
    steps: int = 200
    learning_rate: float = 1.0
    inherited_lr: float = 0.05
    snap_steps: int = 100
    final_lr_factor: float = 0.01  # learning rate at the last step / at the first
    var_lr: float = 0.02  # step-size factor of the free variable leaves while snapping


class OptResult(NamedTuple):
    params: jax.Array   # [B, P, W] optimised parameters
    vidx: jax.Array     # [B, K, V] int32 snapped memory-variable index of each variable leaf
    loss: jax.Array     # [B] eq. 55 with the snapped variables
    matched: jax.Array  # [B] bool
    err: jax.Array      # [B, K, Tt] per-action error
    length: jax.Array   # [B] T'
    gnorm_p: jax.Array  # [B, P] ||dL/dp|| per parameter slot (eq. 57)
    gnorm_v: jax.Array  # [B, K, V] ||dL/dv|| per variable leaf (eq. 57)
    switches: jax.Array  # [B] int32 number of variable switches


def snap(vtemp: jax.Array, mem: jax.Array, mdim: jax.Array, vdim: jax.Array) -> jax.Array:
    """Nearest memory variable of the same dimension for each temporary variable.

    Args:
      vtemp: `[K, V, Tt, W]` temporary parameters.
      mem: `[K, M, Tt, W]` memory each statement reads.
      mdim: `[M]` memory variable dimensions; vdim: `[K, V]` leaf dimensions.

    Returns:
      `[K, V]` int32 indices into the M memory variables.
    """
    d2 = jnp.sum((vtemp[:, :, None] - mem[:, None]) ** 2, axis=(-1, -2))   # [K, V, M]
    same = vdim[:, :, None] == mdim[None, None, :]
    return jnp.argmin(jnp.where(same, d2, jnp.inf), axis=-1).astype(jnp.int32)


def _one(tape: Tape, params0, vidx0, new_param, tr: TraceArrays, cfg: OptConfig):
    ecfg = cfg.eval
    rss = optax.scale_by_rss(initial_accumulator_value=0.1, eps=1e-7)
    active = tape.vdim > 0                                         # [K, V]
    lr_scale = jnp.where(new_param, 1.0, cfg.inherited_lr)[:, None]

    def loss_fn(p, vv):
        ev = evaluate(tape, p, vv, tr, ecfg)
        return ev.loss, ev

    grad_fn = jax.value_and_grad(loss_fn, argnums=(0, 1), has_aux=True)
    grad_p = jax.grad(lambda p, vv: loss_fn(p, vv)[0])
    grad_v = jax.grad(lambda p, vv: loss_fn(p, vv)[0], argnums=1)
    vv0 = gather_vars(tr.mem, vidx0)
    opt0 = rss.init((params0, vv0))

    def lr_at(i):
        frac = i.astype(jnp.float32) / cfg.steps
        return cfg.learning_rate * cfg.final_lr_factor ** frac

    def snap_step(carry, i):
        # parameters descend the loss at the snapped variables; the temporary variables
        # descend it at their own (free) values and snap to the nearest memory variable
        p, vv, vidx, opt, nsw = carry
        vv_mem = gather_vars(tr.mem, vidx)
        gp = grad_p(p, vv_mem)
        gv = grad_v(p, vv)
        upd, opt = rss.update((gp, gv), opt)
        lr = lr_at(i)
        p = p - lr * lr_scale * upd[0]
        vv_free = vv - lr * cfg.var_lr * upd[1]
        new = jnp.where(active, snap(vv_free, tr.mem, tr.mdim, tape.vdim), vidx)
        switched = active & (new != vidx)
        vv = jnp.where(switched[..., None, None], gather_vars(tr.mem, new), vv_free)
        any_sw = jnp.any(switched)
        opt = jax.tree_util.tree_map(lambda a, b: jnp.where(any_sw, b, a), opt, opt0)
        return (p, vv, new, opt, nsw + jnp.sum(switched).astype(jnp.int32)), None

    def param_step(carry, i):
        p, vv_mem, opt = carry
        gp = grad_p(p, vv_mem)
        upd, opt = rss.update(gp, opt)
        return (p - lr_at(i) * lr_scale * upd, vv_mem, opt), None

    carry0 = (params0, vv0, vidx0, opt0, jnp.zeros([], jnp.int32))
    n1 = min(cfg.snap_steps, cfg.steps)
    if n1 > 0:
        (p, _, vidx, opt, nsw), _ = jax.lax.scan(snap_step, carry0, jnp.arange(n1))
        opt_p = opt._replace(sum_of_squares=opt.sum_of_squares[0])
    else:
        p, vidx, nsw = params0, vidx0, jnp.zeros([], jnp.int32)
        opt_p = rss.init(params0)
    vv = gather_vars(tr.mem, vidx)
    if cfg.steps > n1:
        (p, _, _), _ = jax.lax.scan(param_step, (p, vv, opt_p), jnp.arange(n1, cfg.steps))
    vv = gather_vars(tr.mem, vidx)
    (_, ev), (gp, gv) = grad_fn(p, vv)
    gnorm_p = jnp.sqrt(jnp.sum(gp ** 2, -1))
    gnorm_v = jnp.sqrt(jnp.sum(gv ** 2, axis=(-1, -2))) * active
    return OptResult(p, vidx, ev.loss, ev.matched, ev.err, ev.length, gnorm_p, gnorm_v, nsw)


def _optimise(tape: Tape, params0, vidx0, new_param, tr: TraceArrays, cfg: OptConfig):
    _TRACES[0] += 1
    return jax.vmap(_one, in_axes=(0, 0, 0, 0, None, None))(tape, params0, vidx0, new_param,
                                                             tr, cfg)


optimise = jax.jit(_optimise, static_argnames=("cfg",))
optimise.__doc__ = """Optimises B candidates in parallel (one jitted call).

Args:
  tape: `Tape` with a leading B axis.
  params0: `[B, P, W]` initial parameters; vidx0: `[B, K, V]` initial variable choices.
  new_param: `[B, P]` bool, parameters new to this candidate (full learning rate; inherited
    ones use `cfg.inherited_lr`).
  tr: the `TraceArrays` (shared by all candidates).
  cfg: static `OptConfig`.

Returns:
  `OptResult` with a leading B axis.
"""


def _value_and_grads(tape: Tape, params, vidx, tr: TraceArrays, cfg: EvalConfig):
    """Loss and gradients for a batch of candidates (no optimisation): used by tests/bench."""
    def one(t, p, vi):
        vv = gather_vars(tr.mem, vi)
        return jax.value_and_grad(lambda a, b: evaluate(t, a, b, tr, cfg).loss,
                                  argnums=(0, 1))(p, vv)
    return jax.vmap(one)(tape, params, vidx)


value_and_grads = jax.jit(_value_and_grads, static_argnames=("cfg",))
