"""Masked evaluation: out-of-domain points are flagged, never fed to the fit; constant fitting.

`run_tape_masked` is the tape interpreter of `_interpreter.run_tape` with a validity channel:
each function instruction ANDs its domain predicate (`DOMAINS`, lanes below the output
dimension) and the finiteness of its value into a per-time-step flag. The fitting routines
below use it as a mask: flagged points get weight 0 in the fit and a fixed penalty in the loss
(so a program cannot "fit" by leaving the domain), and `domain_report` gives the diagnostic.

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
from collections.abc import Mapping

import jax
import jax.numpy as jnp
import numpy as np

from jaxabs.pimachine._dsl import Call, Param, Program, Var, iter_nodes
from jaxabs.pimachine._functions import BUILTINS, FunctionSet, as_function_set
from jaxabs.pimachine._tape import OP_FN0, OP_PAD, Tape

__all__ = ["run_tape_masked", "basis_values", "levenberg_marquardt", "numpy_eval",
           "DomainReport", "domain_report", "domain_mask"]

_BIG = 1e15


def run_tape_masked(tape: Tape, params: jax.Array, vvals: jax.Array,
                    functions: FunctionSet, S: int):
    """Evaluates one candidate with a validity flag per time step.

    Args:
      tape: one candidate's `Tape` (no batch axis).
      params: `[P, W]`; vvals: `[K, V, Tt, W]` variable-leaf values.
      functions: the static function table (opcode 3 + i is `functions[i]`).
      S: static stack depth.

    Returns:
      `(out [K, Tt, W], ok [K, Tt] bool)`: values (protected outside domains) and whether
      every function on the tape was inside its domain with a finite value below 1e15.
    """
    fns = list(as_function_set(functions, "run_tape_masked").values())
    W = params.shape[-1]
    lanes = jnp.arange(W)

    def statement(ops, args, pos, dims, adims, vv):
        tt = vv.shape[1]

        def step(carry, ins):
            stack, ok = carry
            op, arg, p, d, ad = ins
            a0 = jax.lax.dynamic_index_in_dim(stack, p, 0, keepdims=False)
            a1 = jax.lax.dynamic_index_in_dim(stack, jnp.minimum(p + 1, S - 1), 0,
                                              keepdims=False)
            cases = [a0, vv[arg], jnp.broadcast_to(params[arg][None, :], (tt, W))]
            oks = [jnp.ones((tt, W), bool)] * 3
            for f in fns:
                dims_f = (ad[0], ad[1]) if f.arity == 2 else (ad[0],)
                v = f.impl(a0, a1, dims_f) if f.arity == 2 else f.impl(a0, dims_f)
                cases.append(v)
                dom = f.domain
                fok = jnp.ones((tt, W), bool) if dom is None else (
                    dom(a0, a1, dims_f) if f.arity == 2 else dom(a0, dims_f))
                oks.append(fok)
            keep = (lanes < d) | (op == OP_PAD)
            val = jax.lax.select_n(op, *cases) * keep[None, :].astype(stack.dtype)
            lane_ok = jax.lax.select_n(op, *oks) & (jnp.abs(val) < _BIG)
            step_ok = jnp.all(lane_ok | ~(lanes < d)[None, :], axis=-1)
            ok = ok & jnp.where(op >= OP_FN0, step_ok, True)
            return (jax.lax.dynamic_update_index_in_dim(stack, val, p, 0), ok), None

        stack0 = jnp.zeros((S, tt, W), vv.dtype)
        (stack, ok), _ = jax.lax.scan(step, (stack0, jnp.ones((tt,), bool)),
                                      (ops, args, pos, dims, adims))
        return stack[0], ok

    return jax.vmap(statement)(tape.ops, tape.args, tape.pos, tape.dims, tape.adims, vvals)


def _basis_one(tape, vvals, functions, S, P, W):
    eye = jnp.concatenate([jnp.zeros((1, P)), jnp.eye(P)], 0)          # [P + 1, P]
    ptab = jnp.zeros((P + 1, P, W)).at[:, :, 0].set(eye)

    def one(pt):
        out, ok = run_tape_masked(tape, pt, vvals, functions, S)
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

    functions: tuple[str, ...]
    S: int
    steps: int = 20
    init_damping: float = 1e-2


def _lm_one(tape, params0, vvals, target, weight, cfg: LMConfig):
    P, W = params0.shape
    active = (tape.pdim > 0).astype(jnp.float32)                      # [P]

    def resid(p):
        full = jnp.zeros((P, W)).at[:, 0].set(p)
        out, ok = run_tape_masked(tape, full, vvals, cfg.functions, cfg.S)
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


# ----------------------------------------------------------------------------- numpy side
def numpy_eval(node, variables: Mapping[str, np.ndarray], functions=None):
    """Float64 numpy evaluation of an expression (or per-step program) over T points.

    Args:
      node: a per-step `Program`, an `Action` or an expression.
      variables: name -> `[T]` or `[T, d]` values.
      functions: the `pm.FunctionSet` the calls name (default: every built-in).

    Returns:
      `(value [T, d], ok [T] bool)`: the value and whether every function was inside its
      domain with a finite value.
    """
    if isinstance(node, Program):
        if node.mode != "per_step":
            raise ValueError("numpy_eval: needs a per-step program.")
        node = node.root.arg
    elif hasattr(node, "arg") and not isinstance(node, Call):
        node = node.arg
    fs = BUILTINS if functions is None else as_function_set(functions, "numpy_eval")
    mem = {k: np.asarray(v, np.float64).reshape(len(v), -1) for k, v in variables.items()}
    T = len(next(iter(mem.values())))
    ok = np.ones(T, bool)
    viol: dict[str, int] = {}

    def go(n):
        nonlocal ok
        if isinstance(n, Var):
            if n.name not in mem:
                raise ValueError(f"numpy_eval: unknown variable {n.name!r}.")
            return mem[n.name]
        if isinstance(n, Param):
            return np.broadcast_to(np.asarray(n.value, np.float64), (T, n.dim))
        args = [go(a) for a in n.args]
        if n.fn not in fs:
            raise ValueError(f"numpy_eval: function {n.fn!r} is not in the function set.")
        f = fs[n.fn]
        with np.errstate(all="ignore"):
            val = np.asarray(f.numpy_impl(*args), np.float64)
        if val.ndim < 2:
            val = np.broadcast_to(val.reshape(1, -1), (T, val.size))
        here = np.all(np.isfinite(val) & (np.abs(val) < _BIG), axis=-1)
        dom = f.domain
        if dom is not None and args:
            W = max(a.shape[1] for a in args)
            pad = [np.pad(a, ((0, 0), (0, W - a.shape[1]))) for a in args]
            dims = tuple(a.shape[1] for a in args)
            with np.errstate(all="ignore"):
                dm = np.asarray(dom(*[jnp.asarray(a) for a in pad], dims))
            here &= np.all(dm[:, :val.shape[1]], axis=-1)
        if not np.all(here):
            viol[n.fn] = viol.get(n.fn, 0) + int(np.sum(~here))
        ok = ok & here
        return np.where(here[:, None], val, 0.0)

    value = go(node)
    numpy_eval.last_violations = viol
    return np.asarray(value), ok


@dataclasses.dataclass(frozen=True)
class DomainReport:
    """Where a program leaves its functions' domains on a trace.

    Attributes:
      violations: function name -> number of time steps where it was out of its domain (or
        produced a non-finite value).
      invalid_steps: time steps with at least one violation; total: T.
      message: a readable diagnostic ("" when the program is valid everywhere).
    """

    violations: dict
    invalid_steps: int
    total: int
    message: str

    @property
    def ok(self) -> bool:
        return self.invalid_steps == 0


def domain_report(program: Program, trace, functions=None) -> DomainReport:
    """Diagnoses domain violations of a per-step program on a trace's memory.

    Example:
      >>> r = pm.domain_report(pm.parse("(y (log x))"), trace)
      >>> r.ok, r.message   # (False, '`log` is outside its domain at 12 of 100 steps ...')
    """
    if not isinstance(program, Program):
        raise TypeError(f"domain_report: `program` must be a pm.Program, got {type(program)}.")
    _, ok = numpy_eval(program, trace.variables, functions)
    viol = dict(numpy_eval.last_violations)
    T = len(ok)
    bad = int(np.sum(~ok))
    if bad == 0:
        msg = ""
    else:
        parts = [f"`{f}` is outside its domain at {c} of {T} steps" for f, c in viol.items()]
        msg = ("; ".join(parts) + f" ({bad} steps masked: excluded from the fit and charged "
               "the penalty in the loss; the protected value 0 is emitted there)")
    return DomainReport(viol, bad, T, msg)


def domain_mask(program: Program, trace, functions=None) -> np.ndarray:
    """`[T]` bool: time steps where every function of `program` is inside its domain."""
    return numpy_eval(program, trace.variables, functions)[1]


def uses_functions(program: Program) -> set:
    return {n.fn for n in iter_nodes(program.root) if isinstance(n, Call)}
