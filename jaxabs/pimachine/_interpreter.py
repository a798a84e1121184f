"""The JAX-traced interpreter: postfix tapes evaluated over all time steps at once.

The stack holds whole time series `[S, Tt, W]`: a variable push reads the variable leaf's
values at every step, a parameter push broadcasts, a function combines the top entries. The
same code runs under `vmap` over candidates of different structure (their tapes are data).

Letters: K statements, N tape length, S stack depth, P parameter slots, V variable leaves per
statement, M memory variables, Tt time steps per statement (T in per-step mode, 1 in sequence
mode), W padded width.

References: thesis sec. 5.4.1.2 (forward pass), eq. 55 (loss), eq. 58 (sequence errors).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Mapping
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from jaxabs._validate import fail
from jaxabs.pimachine._dsl import Call, Program, expr_dim, iter_nodes
from jaxabs.pimachine._functions import BUILTINS, FunctionSet, as_function_set
from jaxabs.pimachine._tape import OP_FN0, OP_PAD, Capacity, Tape, bucket, encode
from jaxabs.pimachine._tape import measure as _measure
from jaxabs.pimachine._trace import Spec, Trace

__all__ = ["TraceArrays", "EvalConfig", "run_tape", "evaluate", "make_trace_arrays",
           "execute", "gather_vars"]

_EPS = 1e-12


class TraceArrays(NamedTuple):
    """A trace laid out per statement slot (device arrays)."""

    mem: jax.Array      # [K, M, Tt, W] float32 memory each statement slot reads
    mdim: jax.Array     # [M] int32 dimension of each memory variable
    target: jax.Array   # [K, Tt, W] float32 observed action parameters
    obs_act: jax.Array  # [K, Tt] int32 observed action ids
    valid: jax.Array    # [K, Tt] bool: an observation exists (k, t < T)
    n_obs: jax.Array    # [] int32 T, the observed trace length
    d_max: jax.Array    # [] float32 mismatch error
    e_max: jax.Array    # [] float32 match / termination threshold


@dataclasses.dataclass(frozen=True)
class EvalConfig:
    """Static settings of the interpreter and the loss (hashable)."""

    functions: FunctionSet  # the function table (names are resolved among the built-ins)
    S: int
    mode: str = "per_step"
    action_error: str | Callable = "l2"
    length_error: str | Callable = "none"

    def __post_init__(self):
        object.__setattr__(self, "functions", as_function_set(self.functions, "EvalConfig"))


def gather_vars(mem: jax.Array, vidx: jax.Array) -> jax.Array:
    """Variable-leaf values: `mem [K, M, Tt, W]`, `vidx [K, V]` -> `[K, V, Tt, W]`."""
    return jnp.take_along_axis(mem, vidx[:, :, None, None], axis=1)


_BIG = 1e15  # |value| at or above it is flagged invalid (as is a non-finite value)


def run_tape(tape: Tape, params: jax.Array, vvals: jax.Array, cfg: EvalConfig, *,
             validity: bool = False):
    """Evaluates one candidate's statements.

    Args:
      tape: the candidate's `Tape` (no batch axis).
      params: `[P, W]` parameter table.
      vvals: `[K, V, Tt, W]` values of the variable leaves (memory or temporary parameters).
      cfg: static settings.
      validity: also return the validity channel: each function instruction ANDs its
        `Function.domain` (lanes below its output dimension) and the finiteness of its value
        (magnitude below 1e15) into a per-time-step flag.

    Returns:
      `[K, Tt, W]` the value of each statement's expression (zero for empty slots; outside a
      domain the protected value), and with `validity` also `ok [K, Tt]` bool.
    """
    fns = list(cfg.functions.values())
    S = cfg.S
    W = params.shape[-1]
    lanes = jnp.arange(W)

    def statement(ops, args, pos, dims, adims, vv):
        tt = vv.shape[1]
        true = jnp.ones((tt, W), bool)

        def step(carry, ins):
            stack, ok = carry
            op, arg, p, d, ad = ins
            a0 = jax.lax.dynamic_index_in_dim(stack, p, 0, keepdims=False)
            a1 = jax.lax.dynamic_index_in_dim(stack, jnp.minimum(p + 1, S - 1), 0,
                                              keepdims=False)
            cases = [a0, vv[arg], jnp.broadcast_to(params[arg][None, :], (tt, W))]
            oks = [true] * 3
            for f in fns:
                fargs = (a0, a1, (ad[0], ad[1])) if f.arity == 2 else (a0, (ad[0],))
                cases.append(f.impl(*fargs))
                if validity:
                    oks.append(true if f.domain is None else f.domain(*fargs))
            keep = (lanes < d) | (op == OP_PAD)
            val = jax.lax.select_n(op, *cases) * keep[None, :].astype(stack.dtype)
            if validity:
                lane_ok = jax.lax.select_n(op, *oks) & (jnp.abs(val) < _BIG)
                step_ok = jnp.all(lane_ok | ~(lanes < d)[None, :], axis=-1)
                ok = ok & jnp.where(op >= OP_FN0, step_ok, True)
            return (jax.lax.dynamic_update_index_in_dim(stack, val, p, 0), ok), None

        stack0 = jnp.zeros((S, tt, W), vv.dtype)
        (stack, ok), _ = jax.lax.scan(step, (stack0, jnp.ones((tt,), bool)),
                                      (ops, args, pos, dims, adims))
        return stack[0], ok

    out, ok = jax.vmap(statement)(tape.ops, tape.args, tape.pos, tape.dims, tape.adims, vvals)
    return (out, ok) if validity else out


def _action_errors(out, tape, tr: TraceArrays, cfg: EvalConfig):
    match = tape.act[:, None] == tr.obs_act                     # [K, Tt]
    if callable(cfg.action_error):
        return cfg.action_error(out, tr.target, match, tr.d_max)
    sq = jnp.sum((out - tr.target) ** 2, -1)                     # [K, Tt]
    dist = jnp.sqrt(sq + _EPS) if cfg.action_error == "l2" else sq
    return jnp.where(match, dist, tr.d_max)


def _length_error(t_prog, t_obs, cfg: EvalConfig):
    if callable(cfg.length_error):
        return cfg.length_error(t_prog, t_obs)
    if cfg.length_error == "sq":
        return (t_prog - t_obs) ** 2
    return jnp.zeros([], jnp.float32)


class Evaluation(NamedTuple):
    loss: jax.Array      # [] eq. 55
    err: jax.Array       # [K, Tt] per-action error sigma_act
    counted: jax.Array   # [K, Tt] float32 actions executed and compared
    length: jax.Array    # [] float32 T', number of executed actions (sequence) or T
    matched: jax.Array   # [] bool: the execution trace matches within e_max
    out: jax.Array       # [K, Tt, W] emitted action parameters


def evaluate(tape: Tape, params: jax.Array, vvals: jax.Array, tr: TraceArrays,
             cfg: EvalConfig) -> Evaluation:
    """Runs a candidate and scores it against the trace (eq. 55; eq. 58 in sequence mode).

    per_step: L = sum_t sigma_act; matched iff mean error <= e_max.
    sequence: statement k executes while every earlier action's error is <= e_max (early
    termination, sec. 5.4.1.2); L = sum of executed actions' errors + sigma_len(T', T);
    matched iff T' == T and every error <= e_max.
    """
    out = run_tape(tape, params, vvals, cfg)
    err = _action_errors(out, tape, tr, cfg)
    present = tape.act >= 0                                      # [K]
    validf = tr.valid.astype(jnp.float32)
    t_obs = tr.n_obs.astype(jnp.float32)
    if cfg.mode == "per_step":
        counted = validf * present[:, None].astype(jnp.float32)
        loss = jnp.sum(counted * err) + _length_error(t_obs, t_obs, cfg)
        mean = loss / jnp.maximum(jnp.sum(counted), 1.0)
        return Evaluation(loss, err, counted, t_obs, mean <= tr.e_max, out)
    e0 = err[:, 0]
    ok = jax.lax.stop_gradient((e0 <= tr.e_max) | ~tr.valid[:, 0])
    alive = jnp.cumprod(jnp.concatenate([jnp.ones((1,), bool), ok[:-1]]).astype(jnp.float32))
    executed = alive * present.astype(jnp.float32)
    t_prog = jnp.sum(executed)
    counted = (executed * validf[:, 0])[:, None]
    loss = jnp.sum(counted * err) + _length_error(t_prog, t_obs, cfg)
    all_ok = jnp.all(ok | ~present)
    matched = (t_prog == t_obs) & all_ok & (jnp.sum(present) == tr.n_obs)
    return Evaluation(loss, err, counted, t_prog, matched, out)


def make_trace_arrays(trace: Trace, *, mode: str, K: int, W: int,
                      var_order: list[str], action_index: Mapping[str, int],
                      d_max: float, e_max: float) -> TraceArrays:
    """Lays a trace out per statement slot (host side, numpy -> device)."""
    T = trace.length
    mem_t = np.zeros((len(var_order), trace.variables[var_order[0]].shape[0], W), np.float32)
    mdim = np.zeros((len(var_order),), np.int32)
    for i, name in enumerate(var_order):
        v = trace.variables[name]
        mem_t[i, :, :v.shape[1]] = v
        mdim[i] = v.shape[1]
    th = np.zeros((T, W), np.float32)
    th[:, :trace.thetas.shape[1]] = trace.thetas
    acts = np.array([action_index.get(a, -2) for a in trace.actions], np.int32)
    if mode == "per_step":
        mem = mem_t[None, :, :T]                                   # [1, M, T, W]
        target = th[None]
        obs = acts[None]
        valid = np.ones((1, T), bool)
    else:
        if K < T:
            raise ValueError(f"make_trace_arrays: K={K} statement slots < T={T} actions.")
        idx = np.minimum(np.arange(K), mem_t.shape[1] - 1)
        mem = np.transpose(mem_t[:, idx], (1, 0, 2))[:, :, None, :]  # [K, M, 1, W]
        target = np.zeros((K, 1, W), np.float32)
        target[:T, 0] = th
        obs = np.full((K, 1), -2, np.int32)
        obs[:T, 0] = acts
        valid = np.zeros((K, 1), bool)
        valid[:T] = True
    return TraceArrays(jnp.asarray(mem), jnp.asarray(mdim), jnp.asarray(target),
                       jnp.asarray(obs), jnp.asarray(valid), jnp.asarray(T, jnp.int32),
                       jnp.asarray(d_max, jnp.float32), jnp.asarray(e_max, jnp.float32))


def _eval_config(table: FunctionSet, spec: Spec | None, mode: str, S: int) -> EvalConfig:
    if spec is None:
        return EvalConfig(table, S, mode, "l2", "sq" if mode == "sequence" else "none")
    return EvalConfig(spec.functions.extend(table), S, mode, spec.action_error,
                      spec.resolved_length_error)


_EVAL_JIT = jax.jit(evaluate, static_argnames=("cfg",))


def execute(program: Program, trace: Trace, spec: Spec | None = None, *, functions=None):
    """Runs a program against a trace's memory.

    Args:
      program: a `pm.Program` (per-step: one action per memory step; sequence: statement k
        reads memory at step k).
      trace: a `pm.Trace`; only its memory is read for the emitted actions (its observed
        actions are used for the returned `info`).
      spec: optional `pm.Spec` (its action dimensions and function set are used).
      functions: the `pm.FunctionSet` the program's calls name (default: `spec.functions`
        if given, else every built-in).

    Returns:
      `(actions, thetas)`: the emitted action names (length T for per-step programs, the number
      of statements for sequences) and their parameters `[len(actions), D]` as numpy, with D the
      largest action dimension among the program's actions.

    Example:
      >>> acts, th = execute(parse("(accel (* -4.0 x))"), trace)
    """
    if not isinstance(program, Program):
        fail("execute", "program", "a pm.Program (pm.parse(text))", program, exc=TypeError)
    if not isinstance(trace, Trace):
        fail("execute", "trace", "a pm.Trace", trace, exc=TypeError)
    if spec is not None and not isinstance(spec, Spec):
        fail("execute", "spec", "a pm.Spec or None", spec, exc=TypeError)
    mode = program.mode
    if functions is not None:
        fs = as_function_set(functions, "execute")
    else:
        fs = spec.functions if spec is not None else BUILTINS
    act_dims: dict[str, int] = {}
    var_dims = trace.var_dims
    for s in program.statements:
        act_dims.setdefault(s.name, expr_dim(s.arg, var_dims, fs))
    if spec is not None:
        act_dims.update(spec.actions)
    program.check(var_dims, act_dims, fs)
    table = fs.only({n.fn for n in iter_nodes(program.root) if isinstance(n, Call)})
    K, N, S, P, V = _measure(program)
    if mode == "sequence":
        steps = max(K, 1)
        Kc = bucket(max(K, trace.length), 1)
    else:
        steps, Kc = trace.length, 1
    W = max([*var_dims.values(), *act_dims.values(), trace.thetas.shape[1]])
    cap = Capacity(Kc, bucket(N, 4), bucket(S, 2), bucket(P, 2), bucket(V, 2), W)
    var_order = list(trace.variables)
    action_index = {a: i for i, a in enumerate(sorted(act_dims))}
    cfg = _eval_config(table, spec, mode, cap.S)
    enc = encode(program, cap, functions=cfg.functions,
                 var_index={n: i for i, n in enumerate(var_order)}, var_dims=var_dims,
                 action_index=action_index)
    tr = make_trace_arrays(trace, mode=mode, K=Kc, W=W, var_order=var_order,
                           action_index=action_index, d_max=1.0, e_max=1.0)
    tape = Tape(*[jnp.asarray(x) for x in enc.tape])
    vv = gather_vars(tr.mem, jnp.asarray(enc.vidx))
    out = np.asarray(_EVAL_JIT(tape, jnp.asarray(enc.params), vv, tr, cfg=cfg).out)
    D = max(act_dims[s.name] for s in program.statements)
    if mode == "per_step":
        name = program.root.name
        return [name] * steps, out[0, :, :D].copy()
    names = [s.name for s in program.statements]
    return names, out[:steps, 0, :D].copy()

