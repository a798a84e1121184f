"""Batched A* for large function sets: top-k frontier expansion, dedup, closed-form constants.

The thesis's A* pops one program per iteration and proposes every type-compatible depth-1
subtree at one leaf; with the richer function set (`SR_FUNCTIONS`) that is hundreds of
children per leaf, most of them algebraically equal to one already seen. `induce_batched`:

1. pops the `top_k` lowest-cost programs of the open list per iteration and expands them
   together: every leaf (variable or parameter) is replaced by every depth-1 subtree over the
   concrete variables (each argument a new parameter or a variable), and the whole program is
   wrapped, `(f root s)` / `(f s root)` / `(g root)`, with s a leaf or a unary subtree, and
   every call is pruned to one of its arguments (undoes a wrong choice: `(log q)` -> `q`);
2. deduplicates the children by canonical form (`fast_key`: equal up to parameter values,
   e.g. `(* p (* x y))` = `(* (* y x) q)`, `(* x x)` = `(square x)`), against each other
   and against everything evaluated before;
3. fits their constants without wasted steps: parameters that only scale are first moved out
   of denominators (`_linearise`: `(/ x p)` -> `(* x p')`, same family), then programs
   *linear in their parameters* get the closed-form least-squares fit (float64 basis
   functions on the host with every parameter-free subtree cached for the search,
   `LinearBasis`, and a batched normal-equation solve; `linear_fit=True`, the default), the
   others a few Levenberg-Marquardt steps on `lm_points` of the fit points with warm starts
   from the parent's values (vmapped, jitted); out-of-domain points are masked out of the
   fit and charged a penalty. A nonlinear child cut by `max_nonlinear` is not marked seen,
   and a linear child replaces a nonlinear representative of its family;
4. scores f = C(rho) + loss_weight * L (eq. 56; L the mean absolute error, loss weight 10 per
   percent of relative error by default) and returns the first popped program that matches
   within e_max, after a float64 refit and re-check on all points, pruned of parts the fit
   made inert (`(+ 1e-9 v)` -> `v`) while it still matches. Children are fitted in chunks
   (best parents first); once one matches, the rest of the iteration is deferred.

The search runs on a random subsample of `fit_points` steps (matches are re-checked on the
whole trace), and every jitted call has bucketed shapes (batch, tape) independent of the
problem, so compiles are shared by all problems of a process.

Limitations: per-step programs with one scalar action and scalar memory variables (laws
y = f(x_1..x_n)); use `pm.induce` for vector programs and sequences.

Letters: B candidates, P parameter slots, V variable leaves, Tt fit points, W = 1.

References: thesis sec. 5.4.3 (A* over ASTs), eq. 56 (priority), eq. 55 (loss).
"""

from __future__ import annotations

import dataclasses
import heapq
import itertools
import math
import time
from collections.abc import Mapping

import jax
import jax.numpy as jnp
import numpy as np

from jaxabs import _validate as _v
from jaxabs.pimachine import _search_ckpt as _ckpt
from jaxabs.pimachine._dsl import Action, Call, Param, Program, Var, check_symbol, iter_nodes
from jaxabs.pimachine._dsl import replace_at as _replace
from jaxabs.pimachine._entry import check_search_args
from jaxabs.pimachine._functions import SR_FUNCTIONS, as_function_set
from jaxabs.pimachine._host import numpy_eval
from jaxabs.pimachine._interpreter import EvalConfig, run_tape
from jaxabs.pimachine._linear_host import LinearBasis
from jaxabs.pimachine._masked import LMConfig, basis_values, levenberg_marquardt
from jaxabs.pimachine._search import InductionResult, Scored, _Problem, _Strategy, induce, score
from jaxabs.pimachine._simplify import fast_key
from jaxabs.pimachine._tape import Capacity, Tape, bucket, encode, measure
from jaxabs.pimachine._trace import SearchConfig, Spec, Trace

__all__ = ["BatchedSearch", "induce_batched", "regress", "param_degree", "warm_up",
           "EXACT_TOLERANCE"]


# ----------------------------------------------------------------------------- structure
def param_degree(node) -> float:
    """Polynomial degree of an expression in its parameters (inf: not polynomial).

    A program is linear in its parameters (closed-form least squares applies) iff its degree
    is <= 1; `let`-shared and vector parameters count as nonlinear (inf).
    """
    if isinstance(node, Param):
        return 1.0 if (node.dim == 1 and (node.name is None or _is_new(node))) else math.inf
    if isinstance(node, Var):
        return 0.0
    ds = [param_degree(a) for a in node.args]
    if node.fn in ("+", "-"):
        return max(ds)
    if node.fn in ("*", "mul"):
        return ds[0] + ds[1]
    if node.fn == "/":
        return ds[0] if ds[1] == 0 else math.inf
    return 0.0 if all(d == 0 for d in ds) else math.inf


def _paths(node, path=()):
    """(path, node) of every node, preorder."""
    yield path, node
    for i, a in enumerate(node.args if isinstance(node, Call) else ()):
        yield from _paths(a, path + (i,))


def _leaf_paths(node):
    return [p for p, n in _paths(node) if not isinstance(n, Call) or not n.args]


def _call_paths(node):
    """(path, node) of every call with arguments, root included."""
    return [(p, n) for p, n in _paths(node) if isinstance(n, Call) and n.args]


_NEW = "__new"  # name prefix marking a new parameter until it is fitted (unique per leaf)
_NEW_IDS = itertools.count()


def _newp():
    return Param((1.0,), f"{_NEW}{next(_NEW_IDS)}")


def _is_new(p: Param) -> bool:
    return p.name is not None and p.name.startswith(_NEW)


class _Proposals:
    """Leaves and depth-1 subtrees over concrete variables (scalar DSL)."""

    def __init__(self, variables, functions, wrap_partners):
        self.vars = [Var(v) for v in variables]
        self.table = functions = as_function_set(functions, "_Proposals")
        self.functions = [f for f, fn in functions.items() if fn.arity > 0]
        self.consts = [Call(f, ()) for f, fn in functions.items() if fn.arity == 0]
        leaves = ["P", *self.vars, *self.consts]
        subs = []
        for fname in self.functions:
            fn = functions[fname]
            if fn.arity == 1:
                subs += [("u", fname, v) for v in self.vars]
                continue
            for i, a in enumerate(leaves):
                for j, b in enumerate(leaves):
                    has_var = isinstance(a, Var) or isinstance(b, Var)
                    if not has_var or (fn.commutative and j < i):
                        continue
                    if a == b and fname in ("-", "/"):
                        continue
                    subs.append(("b", fname, a, b))
        self.subtrees = subs
        self.leaves = leaves
        unary = [s for s in subs if s[0] == "u"]
        self.wrap = leaves + (unary if wrap_partners == "unary" else subs)

    @staticmethod
    def build(s):
        if s == "P":
            return _newp()
        if isinstance(s, (Var, Call)):
            return s
        if s[0] == "u":
            return Call(s[1], (s[2],))
        return Call(s[1], (_Proposals.build(s[2]), _Proposals.build(s[3])))

    def children(self, expr):
        """All children expressions of `expr` (None: the empty program)."""
        if expr is None:
            return [self.build(s) for s in self.leaves + self.subtrees]
        out = []
        for path in _leaf_paths(expr):
            for s in self.subtrees:
                out.append(_replace(expr, path, self.build(s)))
        for path, node in _call_paths(expr):
            for arg in node.args:  # prune: a call replaced by one of its arguments
                out.append(_replace(expr, path, arg))
        for fname in self.functions:
            fn = self.table[fname]
            if fn.arity == 1:
                out.append(Call(fname, (expr,)))
                continue
            for s in self.wrap:
                node = self.build(s)
                out.append(Call(fname, (expr, node)))
                if not fn.commutative:
                    out.append(Call(fname, (node, expr)))
        return out


def _finalise_params(expr, values):
    """Replaces parameter leaves (preorder) by fitted values; marks none as new."""
    it = iter(values)

    def go(n):
        if isinstance(n, Param):
            return Param((float(next(it)),))
        if isinstance(n, Call):
            return Call(n.fn, tuple(go(a) for a in n.args))
        return n
    return go(expr)


def _param_values(expr):
    return [(n.value[0], _is_new(n)) for n in iter_nodes(expr) if isinstance(n, Param)]


# ----------------------------------------------------------------------------- context
class _Ctx(_Problem):
    """The batched search's context: the fit subsample, the LM's subset, the host basis."""

    K = W = 1  # one scalar statement

    def __init__(self, trace: Trace, spec: Spec, cfg: BatchedSearch, key,
                 search_config: SearchConfig):
        super().__init__(trace, spec, key)
        (self.action,) = spec.actions
        search_config.reject("induce_batched", ("max_size", "k_best"),
                             " (the batched search's own knobs are pm.BatchedSearch fields)")
        sc = self.search_config = search_config.resolve(spec.mode)
        self.max_size, self.k_best = sc.max_size, sc.k_best
        self.cfg, rng = cfg, self.rng
        self.props = _Proposals(self.var_order, self.functions, cfg.wrap_partners)
        T = trace.length
        y_all = trace.thetas[:, 0].astype(np.float64)
        idx = np.sort(rng.choice(T, size=cfg.fit_points, replace=False)) \
            if T > cfg.fit_points else np.arange(T)
        self.idx = idx
        self.Tt = bucket(len(idx), 8)
        self.y = np.zeros(self.Tt)
        self.y[:len(idx)] = y_all[idx]
        self.w = np.zeros(self.Tt)
        self.w[:len(idx)] = 1.0
        self.n_fit = len(idx)
        mem = np.zeros((len(self.var_order), self.Tt), np.float32)
        for i, n in enumerate(self.var_order):
            mem[i, :len(idx)] = trace.variables[n][idx, 0]
        self.mem = mem
        self.y_all = y_all
        self.rms = float(np.sqrt(np.mean(y_all ** 2))) or 1.0
        lw = spec.loss_weight
        self.loss_weight = 1000.0 / self.rms if lw is None else float(lw) * T
        self.penalty = cfg.penalty * self.rms
        # candidates within `screen` get the float64 refit on all points against e_max
        self.screen = max(self.e_max, cfg.screen * self.rms)
        self.linear_evals = 0
        self.nonlinear_evals = 0
        self.duplicates = 0
        self.basis = LinearBasis(mem, self.var_index, self.functions)
        if self.n_fit > cfg.lm_points:  # the LM's (evenly spread) subset of the fit points
            sub = np.round(np.linspace(0, self.n_fit - 1, cfg.lm_points)).astype(int)
        else:
            sub = np.arange(self.Tt)
        self.lm_mem, self.lm_y, self.lm_w = mem[:, sub], self.y[sub], self.w[sub]

    def program(self, expr) -> Program:
        return Program(Action(self.action, expr))

    def capacity(self, needs: np.ndarray) -> Capacity:
        """Few buckets: N a power of two >= 8, S = V = N / 2 (enough for any expression of N
        nodes) and P a power of two >= 4 (the LM's Jacobian costs ~P), so a search meets at
        most three shapes at the default `max_size` and `warm_up` compiles them ahead."""
        n = bucket(needs[:, 1].max(), 8)
        s, v = (max(n // 2, bucket(needs[:, i].max(), 4)) for i in (2, 4))
        return Capacity(self.K, n, s, bucket(needs[:, 3].max(), 4), v, self.W)


_SEEN_SHAPES: set = set()


def _timed(ctx, key, fn, *args, **kw):
    """Calls a jitted `fn`; the first call of a shape adds its compile time (first call minus
    a second, compiled, call) to `ctx.compile_seconds`."""
    t0 = time.perf_counter()
    out = jax.tree_util.tree_map(np.asarray, fn(*args, **kw))
    if key not in _SEEN_SHAPES:
        _SEEN_SHAPES.add(key)
        first = time.perf_counter() - t0
        t1 = time.perf_counter()
        jax.tree_util.tree_map(np.asarray, fn(*args, **kw))
        ctx.compile_seconds += max(0.0, first - (time.perf_counter() - t1))
    return out


def _warm_exprs(ctx: _Ctx):
    """One expression per shape (`_Ctx.capacity`) of programs within `max_size`: fitting them
    compiles every shape the search's Levenberg-Marquardt and scoring calls meet."""
    x = Var(ctx.var_order[0])
    binary = [f for f, fn in ctx.functions.items() if fn.arity == 2]
    if not binary:
        return []
    caps = {}
    for k in range(ctx.max_size // 2 + 1):          # k parameters, m more variable leaves
        for m in range(ctx.max_size // 2 + 1):
            expr = x
            for leaf in [None] * k + [x] * m:
                expr = Call(binary[0], (expr, _newp() if leaf is None else leaf))
            if _stats(expr)[3] > ctx.max_size:
                break
            cap = ctx.capacity(np.array([measure(ctx.program(expr))]))
            caps.setdefault(cap, expr)
    return list(caps.values())


def _shape_keys(ctx: _Ctx, cap: Capacity):
    """The `_timed` keys of the LM and scoring calls for tapes of capacity `cap`."""
    lcfg = LMConfig(ctx.functions, cap.S, steps=ctx.cfg.lm_steps)
    B = ctx.cfg.batch
    return (("lm", cap, B, len(ctx.lm_y), lcfg), ("eval", cap, B, ctx.Tt, ctx.functions))


def warm_up(ctx: _Ctx) -> float:
    """Compiles the nonlinear fits' shapes not compiled yet in this process (seconds)."""
    t0 = time.perf_counter()
    exprs = [e for e in _warm_exprs(ctx) if not all(
        k in _SEEN_SHAPES for k in _shape_keys(
            ctx, ctx.capacity(np.array([measure(ctx.program(e))]))))]
    if exprs and ctx.cfg.max_nonlinear > 0:
        before = ctx.compile_seconds, ctx.evaluations, ctx.rng.bit_generator.state
        for e in exprs:
            _fit_nonlinear(ctx, [e])
        ctx.compile_seconds, ctx.evaluations = before[:2]
        ctx.rng.bit_generator.state = before[2]  # the search is the same with or without it
    return time.perf_counter() - t0


def _encode_batch(ctx: _Ctx, progs):
    needs = np.array([measure(p) for p in progs])
    cap = ctx.capacity(needs)
    encs = [encode(p, cap, functions=ctx.functions, var_index=ctx.var_index,
                   var_dims=ctx.var_dims, action_index={ctx.action: 0}) for p in progs]
    return cap, encs


def _pad_rows(rows, B):
    n = len(rows)
    n_pad = -(-n // B) * B
    return rows + [rows[0]] * (n_pad - n)


def _vvals(ctx, vidx):
    # vidx [B, 1, V] -> [B, 1, V, Tt, 1]
    return ctx.mem[vidx][..., None]


def _fit_linear(ctx: _Ctx, exprs):
    """Closed-form least squares for expressions linear in their parameters."""
    if ctx.cfg.host_basis:
        nps = [_stats(e)[1] for e in exprs]
        phi, ok, active = ctx.basis(exprs, max(1, max(nps)))
        loss, q = _solve_linear(ctx, phi, ok, active)
        return loss, [q[i, :nps[i]] for i in range(len(exprs))], None
    progs = [ctx.program(e) for e in exprs]
    cap, encs = _encode_batch(ctx, progs)
    B = ctx.cfg.batch  # one batch size: compiles once per tape bucket
    rows = _pad_rows(list(range(len(encs))), B)
    tape = Tape(*[np.stack([getattr(encs[i].tape, f) for i in rows]) for f in Tape._fields])
    vidx = np.stack([encs[i].vidx for i in rows])
    out_loss, out_params = [], []
    for c in range(len(rows) // B):
        sl = slice(c * B, (c + 1) * B)
        tb = Tape(*[jnp.asarray(x[sl]) for x in tape])
        phi, ok = _timed(ctx, ("basis", cap, B, ctx.Tt, ctx.functions), basis_values, tb,
                         jnp.asarray(_vvals(ctx, vidx[sl])), functions=ctx.functions, S=cap.S)
        loss, q = _solve_linear(ctx, phi[..., 0].astype(np.float64), ok, tape.pdim[sl] > 0)
        out_loss.append(loss)
        out_params.append(q)
    loss = np.concatenate(out_loss)[:len(encs)]
    params = np.concatenate(out_params)[:len(encs)]
    return loss, [params[i, :progs[i].num_params] for i in range(len(encs))], encs


def _solve_linear(ctx: _Ctx, phi, ok, active):
    """Weighted least squares per candidate: `(loss [B], params [B, P])`.

    phi `[B, P+1, Tt]` float64 basis (phi_0 the parameter-free part), ok `[B, Tt]` validity,
    active `[B, P]` used parameter slots.
    """
    w = ctx.w[None, :] * ok                                   # [B, Tt]
    phi = np.where(ok[:, None, :], phi, 0.0)                  # flagged points: weight 0
    A = phi[:, 1:] * active[:, :, None]                       # [B, P, Tt]
    r0 = ctx.y[None, :] - phi[:, 0]
    with np.errstate(all="ignore"):
        scale = np.sqrt(np.einsum("bpt,bt,bpt->bp", A, w, A)) + 1e-300
        An = A / scale[:, :, None]
        H = np.einsum("bpt,bt,bqt->bpq", An, w, An)
        g = np.einsum("bpt,bt,bt->bp", An, w, r0)
    P = H.shape[-1]
    H = H + (1e-10 + 1e-12 * np.trace(H, axis1=1, axis2=2))[:, None, None] * np.eye(P)
    H = H + np.eye(P)[None] * (~active)[:, :, None]
    H = np.where(np.isfinite(H), H, 0.0)
    g = np.where(np.isfinite(g), g, 0.0)
    with np.errstate(all="ignore"):
        q = np.linalg.solve(H, g[..., None])[..., 0] / scale * active
        resid = r0 - np.einsum("bp,bpt->bt", q, A)
    q = np.where(np.isfinite(q), q, 0.0)
    return _loss(ctx, resid, ok), q


def _loss(ctx, resid, ok):
    """Mean absolute error over the fit points; masked points cost the penalty."""
    valid = ctx.w[None, :] > 0
    err = np.where(ok, np.abs(resid), ctx.penalty)
    with np.errstate(all="ignore"):
        loss = np.sum(np.where(valid, err, 0.0), -1) / ctx.n_fit
    return np.where(np.isfinite(loss), loss, np.inf)


def _fit_nonlinear(ctx: _Ctx, exprs):
    """Levenberg-Marquardt (restarts x candidates in one call) for the other programs."""
    progs = [ctx.program(e) for e in exprs]
    cap, encs = _encode_batch(ctx, progs)
    R = ctx.cfg.restarts
    init = []
    owner = []
    for i, e in enumerate(exprs):
        vals = _param_values(e)
        for r in range(R):
            p = np.zeros((cap.P, 1), np.float32)
            for j, (v, new) in enumerate(vals):
                if new:
                    p[j, 0] = 1.0 if r == 0 else ctx.rng.normal()
                else:
                    p[j, 0] = v
            init.append(p)
            owner.append(i)
    B = ctx.cfg.batch
    rows, tape, vidx, p0 = _stack_rows(encs, owner, init, B)
    lcfg = LMConfig(ctx.functions, cap.S, steps=ctx.cfg.lm_steps)
    fitted, sse = [], []
    for c in range(len(rows) // B):
        sl = slice(c * B, (c + 1) * B)
        tb = Tape(*[jnp.asarray(x[sl]) for x in tape])
        p, s = _timed(ctx, ("lm", cap, B, len(ctx.lm_y), lcfg), levenberg_marquardt, tb,
                      jnp.asarray(p0[sl]), jnp.asarray(ctx.lm_mem[vidx[sl]][..., None]),
                      jnp.asarray(ctx.lm_y, jnp.float32), jnp.asarray(ctx.lm_w, jnp.float32),
                      lcfg)
        fitted.append(p)
        sse.append(s)
    fitted = np.concatenate(fitted)[:len(init)]
    # score every restart with the masked mean absolute error (basis pass at the solution)
    losses = _score_params(ctx, cap, encs, owner, fitted)
    best_loss, best_p = [], []
    owner = np.array(owner)
    for i in range(len(exprs)):
        rows_i = np.nonzero(owner == i)[0]
        r = rows_i[np.argmin(losses[rows_i])]
        best_loss.append(losses[r])
        best_p.append(fitted[r, :progs[i].num_params, 0].astype(np.float64))
    return np.array(best_loss), best_p, encs


def _stack_rows(encs, owner, params, B):
    """Rows padded to a multiple of B: `(rows, tape, vidx [R, ...], params [R, ...])`."""
    rows = _pad_rows(list(range(len(owner))), B)
    tape = Tape(*[np.stack([getattr(encs[owner[i]].tape, f) for i in rows])
                  for f in Tape._fields])
    vidx = np.stack([encs[owner[i]].vidx for i in rows])
    return rows, tape, vidx, np.stack([params[i] for i in rows])


def _score_params(ctx, cap, encs, owner, params):
    B = ctx.cfg.batch
    rows, tape, vidx, pp = _stack_rows(encs, owner, params, B)
    out = []
    for c in range(len(rows) // B):
        sl = slice(c * B, (c + 1) * B)
        tb = Tape(*[jnp.asarray(x[sl]) for x in tape])
        o, ok = _timed(ctx, ("eval", cap, B, ctx.Tt, ctx.functions), _EVAL, tb,
                       jnp.asarray(pp[sl]), jnp.asarray(_vvals(ctx, vidx[sl])),
                       functions=ctx.functions, S=cap.S)
        out.append(_loss(ctx, ctx.y[None, :] - o[:, 0, :, 0], ok[:, 0]))
    return np.concatenate(out)[:len(owner)]


def _eval_batch(tape, params, vvals, functions, S):
    cfg = EvalConfig(functions, S)
    return jax.vmap(lambda t, p, v: run_tape(t, p, v, cfg, validity=True))(tape, params, vvals)


_EVAL = jax.jit(_eval_batch, static_argnames=("functions", "S"))


# ----------------------------------------------------------------------------- full refit
def _refit_full(ctx: _Ctx, expr):
    """Float64 refit on all trace points: (expr with fitted params, mean abs error, ok frac)."""
    from scipy.optimize import least_squares
    variables = ctx.trace.variables
    y = ctx.y_all
    n_p = len(_param_values(expr))
    vals = [v for v, _ in _param_values(expr)]

    def evaluate(p):
        val, ok = numpy_eval(_finalise_params(expr, p), variables, ctx.functions)
        return val[:, 0], ok

    if n_p and param_degree(expr) <= 1:
        base, ok = evaluate(np.zeros(n_p))
        cols = [evaluate(np.eye(n_p)[j])[0] - base for j in range(n_p)]
        A = np.stack(cols, 1)[ok]
        p, *_ = np.linalg.lstsq(A, (y - base)[ok], rcond=None)
    elif n_p:
        def res(p):
            v, ok = evaluate(p)
            return np.where(ok, v - y, ctx.penalty)
        try:
            p = least_squares(res, np.asarray(vals, np.float64), method="lm",
                              max_nfev=200 * (n_p + 1)).x
        except (ValueError, np.linalg.LinAlgError):
            p = np.asarray(vals, np.float64)
    else:
        p = np.zeros(0)
    p = np.where(np.isfinite(p), p, 0.0)
    val, ok = evaluate(p)
    err = np.where(ok, np.abs(val - y), ctx.penalty)
    return _finalise_params(expr, p), float(np.mean(err)), float(np.mean(ok))


def _prune_matched(ctx: _Ctx, expr, loss):
    """Occam step on a verified match: while replacing a call by one of its subtrees still
    matches on all points (after a refit), take the smallest such program.

    Removes parts the fit made inert, e.g. `(* (* m r) (+ p v))` with p ~ 1e-9 -> `(* (* m r)
    v)`, or `(log (exp v))` -> `v`; returns `(expr, loss)`.
    """
    while True:
        best = None
        for path, node in _call_paths(expr):
            for arg in list(iter_nodes(node))[1:]:
                cand = _replace(expr, path, arg)
                if not _stats(cand)[1] and not _stats(cand)[2]:
                    continue
                cand, lo, _ = _refit_full(ctx, cand)
                if lo <= ctx.e_max and (best is None or _stats(cand)[3] < _stats(best[0])[3]):
                    best = (cand, lo)
        if best is None:
            return expr, loss
        expr, loss = best


# ----------------------------------------------------------------------------- search
class _Node:
    """An evaluated candidate; its fitted expression is built only when needed."""

    __slots__ = ("template", "params", "loss", "complexity", "cost", "matched", "iteration",
                 "key", "_expr")

    def __init__(self, template, params, loss, complexity, cost, matched, iteration, key):
        self.template, self.params, self.loss = template, params, loss
        self.complexity, self.cost, self.matched = complexity, cost, matched
        self.iteration, self.key, self._expr = iteration, key, None

    @property
    def expr(self):
        if self._expr is None:
            self._expr = _finalise_params(self.template, self.params)
        return self._expr

    def scored(self, ctx) -> Scored:
        return Scored(ctx.program(self.expr), self.loss, self.complexity, self.matched,
                      self.iteration, self.cost)


def _stats(e):
    """(depth, #parameters, #variables, size) of an expression, as `Program` counts them."""
    if isinstance(e, Param):
        return 0, 1, 0, 1
    if isinstance(e, Var):
        return 0, 0, 1, 1
    if not e.args:
        return 0, 0, 0, 1
    sub = [_stats(a) for a in e.args]
    return (1 + max(x[0] for x in sub), sum(x[1] for x in sub), sum(x[2] for x in sub),
            1 + sum(x[3] for x in sub))


def _check(trace, spec):
    if spec.mode != "per_step" or len(spec.actions) != 1:
        raise ValueError("induce_batched: needs a per-step `spec` with exactly one action "
                         "(use pm.induce for sequences and several actions).")
    (a, d), = spec.actions.items()
    if d != 1 or any(v != 1 for v in trace.var_dims.values()):
        raise ValueError("induce_batched: needs a scalar action and scalar memory variables "
                         "(use pm.induce for vector programs).")
    if set(trace.actions) - {a}:
        raise ValueError(f"induce_batched: every trace action must be {a!r}.")


def _free(n) -> bool:
    return isinstance(n, Param) and n.dim == 1 and (n.name is None or _is_new(n))


def _scaled(x):
    """`x * p'` with a new parameter p', rewritten by `_linearise`'s rules."""
    return _rewrite(Call("*", (x, _newp())))


def _linearise(node):
    """The same family, with parameters that only scale moved out of denominators.

    `(/ a p)` -> `(* a p')`, `(/ a (/ p c))` -> `(* (* a c) p')`, `(/ a (* p c))` ->
    `(* (/ a c) p')`, `(* p q)` -> `p'`, `(* q (* p x))` -> `(* p x)`, `(* q (+ p x))` ->
    `(+ p' (* x q'))` and a variable-free subtree with a free parameter (`(sin p)`,
    `(+ p q)`) -> `p'` (p, q scalar parameters; p' new): the family is kept or widened
    (p' = 1/p; sin(p) ranges over fewer values than p'), and it is linear in its
    parameters, so the closed-form fit applies instead of Levenberg-Marquardt (which may stop
    in a poor optimum in `lm_steps` steps, and costs ~10x more).
    """
    return _linearise_rec(node)[0]


def _linearise_rec(node):
    """`(rewritten node, has a variable, has a free parameter)`."""
    if isinstance(node, Var):
        return node, True, False
    if not isinstance(node, Call) or not node.args:
        return node, False, _free(node)
    parts = [_linearise_rec(a) for a in node.args]
    has_var = any(p[1] for p in parts)
    has_free = any(p[2] for p in parts)
    if not has_var and has_free:
        return _newp(), False, True  # variable-free: a constant
    if not has_free:
        return node, has_var, False  # nothing to rewrite below
    args = tuple(p[0] for p in parts)
    same = all(a is b for a, b in zip(args, node.args, strict=True))
    return _rewrite(node if same else Call(node.fn, args)), has_var, True  # keeps identity


def _rewrite(node):
    """`_linearise`'s rules at the root of `node` (its arguments already rewritten)."""
    args = node.args
    if node.fn == "/" and len(args) == 2:
        a, b = args
        if _free(b):
            return _scaled(a)
        if isinstance(b, Call) and b.fn == "/" and _free(b.args[0]):
            return _scaled(Call("*", (a, b.args[1])))
        if isinstance(b, Call) and b.fn == "*" and (_free(b.args[0]) or _free(b.args[1])):
            c = b.args[1] if _free(b.args[0]) else b.args[0]
            return _scaled(Call("/", (a, c)))
    if node.fn == "*" and len(args) == 2 and (_free(args[0]) or _free(args[1])):
        s = args[1] if _free(args[0]) else args[0]
        if _free(s):
            return _newp()
        if isinstance(s, Call) and s.fn == "*" and any(_free(a) for a in s.args):
            return s  # q * (p * x) -> p * x
        if isinstance(s, Call) and s.fn in ("+", "-") and any(_free(a) for a in s.args):
            # q * (p + x) -> p' + x * q'  (and likewise for -, either order)
            return Call(s.fn, tuple(_newp() if _free(a) else _scaled(a) for a in s.args))
    return node


def _expand(ctx, parents, seen: dict, limit: int, late=None):
    """New children of `parents` (at most `limit`), deduplicated: `(children, n_duplicates,
    cut)`.

    Each child is `(expr, key, stats)`; a key is taken once, except that a child linear in its
    parameters replaces a nonlinear representative (the closed-form fit finds the optimum LM
    may miss). `late()` (checked every 256 children) True stops the expansion with `cut`
    True: the children made so far are kept (and seen), the rest come when the parent is
    expanded again.
    """
    cfg = ctx.cfg
    n_dup, out = 0, []
    for parent in parents:
        for i, ch in enumerate(ctx.props.children(parent)):
            if len(out) >= limit:
                break
            if late is not None and i % 256 == 255 and late():
                return out, n_dup, True
            if cfg.linear_fit:
                ch = _linearise(ch)
            st = _stats(ch)
            if st[3] > ctx.max_size:
                continue
            k = fast_key(ch) if cfg.dedup else str(ch)
            is_lin = cfg.linear_fit and param_degree(ch) <= 1
            if k in seen and (seen[k] or not is_lin):
                n_dup += 1
                continue
            seen[k] = is_lin
            out.append((ch, k, st))
    return out, n_dup, False


def _partition(ctx, children):
    """`(linear, nonlinear)` children (all nonlinear when `linear_fit` is off)."""
    lin, non = [], []
    for c in children:
        (lin if ctx.cfg.linear_fit and param_degree(c[0]) <= 1 else non).append(c)
    return lin, non


def _cap_nonlinear(ctx, non, seen: dict):
    """The first `max_nonlinear` nonlinear children; the others are dropped *unseen* (their
    family can come back later)."""
    if not ctx.cfg.linear_fit:
        return non
    for c in non[ctx.cfg.max_nonlinear:]:
        if seen.get(c[1]) is False:
            del seen[c[1]]
    return non[:ctx.cfg.max_nonlinear]


def _cell(nd) -> tuple:
    """A node's quality-diversity cell: (expression size, root function or leaf kind)."""
    t = nd.template
    return (_stats(t)[3], t.fn if isinstance(t, Call) else type(t).__name__)


def _power(x, k: int, table):
    """x**k (k >= 1) with the set's square / cube where it has them, else products."""
    if k == 1:
        return x
    if k == 2 and "square" in table:
        return Call("square", (x,))
    if k == 3 and "cube" in table:
        return Call("cube", (x,))
    if k >= 3 and "cube" in table:
        return Call("*", (Call("cube", (x,)), _power(x, k - 3, table)))
    return Call("*", (x, _power(x, k - 1, table)))


def _power_law_seeds(ctx) -> list:
    """The power law through the fit points as a first child: `p * prod x_i**a_i`.

    `log|y| = c + sum a_i log|x_i|` by least squares over the variables that keep one sign
    on the fit points (when y does), exponents rounded to halves (at most 6 in magnitude);
    the child is fitted (closed form) before the first expansion, so a law that is a
    product of powers is found at once, and a near one (times cos theta, say) is a parent
    one step from it. Returns `[]` when y changes sign, the set lacks `*` (or `/`, `sqrt`
    for the exponents found), every exponent rounds to 0, or the law exceeds `max_size`.
    """
    table, n = ctx.functions, ctx.n_fit
    y = ctx.y[:n]
    if "*" not in table or n < 4 or not (np.all(y > 0) or np.all(y < 0)):
        return []
    names, cols = [], []
    for i, v in enumerate(ctx.var_order):
        x = ctx.mem[i, :n].astype(np.float64)
        if np.all(x > 0) or np.all(x < 0):
            names.append(v)
            cols.append(np.log(np.abs(x)))
    if not names:
        return []
    A = np.stack([np.ones(n)] + cols, 1)
    coef, *_ = np.linalg.lstsq(A, np.log(np.abs(y)), rcond=None)
    exps = np.clip(np.round(2 * coef[1:]) / 2, -6, 6)
    num, den = [], []
    for v, e in zip(names, exps, strict=True):
        if e == 0:
            continue
        k, half = int(abs(e)), abs(e) % 1 == 0.5
        if half and "sqrt" not in table:
            return []
        x = Var(v)
        parts = ([_power(x, k, table)] if k else []) + ([Call("sqrt", (x,))] if half else [])
        (num if e > 0 else den).extend(parts)
    if not num and not den or (den and "/" not in table):
        return []

    def product(fs):
        out = fs[0]
        for f in fs[1:]:
            out = Call("*", (out, f))
        return out
    body = product(num) if num else None
    if den:
        body = Call("/", (body if body is not None else _newp(), product(den)))
        expr = _linearise(Call("*", (_newp(), body))) if num else _linearise(body)
    else:
        expr = Call("*", (_newp(), body))
    st = _stats(expr)
    if st[3] > ctx.max_size:
        return []
    return [(expr, fast_key(expr), st)]


def _enc_child(c):
    return None if c is None else [_ckpt.enc(c[0]), c[1], list(c[2])]


def _dec_child(d):
    return None if d is None else (_ckpt.dec(d[0]), d[1], tuple(d[2]))


def _enc_expr(e):
    return None if e is None else _ckpt.enc(e)


def _dec_expr(d):
    return None if d is None else _ckpt.dec(d)


_MEMORY = {"frontier": (_enc_expr, _dec_expr), "pending_parents": (_enc_expr, _dec_expr),
           "pending": (_enc_child, _dec_child), "backlog": (_enc_child, _dec_child)}


class _Batched(_Strategy):
    """`BatchedSearch`'s iteration on the shared `SearchState` (its base class)."""

    history_keys = ("duplicates", "linear", "nonlinear")
    counters = ("evaluations", "linear_evals", "nonlinear_evals", "duplicates",
                "compile_seconds")

    def validate(self, trace, spec):
        _check(trace, spec)

    def match_count(self, ctx) -> int:
        return 1  # the batched loss is already the mean error

    def start(self, trace, spec, key, config):
        ctx = _Ctx(trace, spec, self, key, config)
        seeds = _power_law_seeds(ctx) if self.power_law else []
        memory = {"frontier": [None], "pending": seeds, "pending_parents": [], "backlog": [],
                  "rejected": set(), "found_at": {}, "timing": {}, "archive": {},
                  "expanded": set()}
        return ctx, [], memory

    def settings(self, ctx):
        return (self, ctx.search_config)

    def done(self, state):
        m = state.memory
        return state.found is not None or not (m["frontier"] or m["pending"] or
                                               m["pending_parents"] or m["backlog"])

    def expand(self, state, max_seconds, count_compile):
        """Expand the frontier (deferred work first), fit, push, pop the next `top_k`."""
        ctx, m, it, w = state.ctx, state.memory, state.iteration, state.ctx.weights
        scored: list[_Node] = []
        todo, pending = m["pending"], []  # deferred children come first
        parents = m["pending_parents"] + m["frontier"]
        m["pending"], m["pending_parents"] = pending, []

        def late():
            return max_seconds is not None and state.clock(count_compile) > max_seconds

        def halt():
            # a child already matches: the rest (worse parents, or LM fits) only if needed
            return late() or (self.early_exit and any(nd.matched for nd in scored))

        def fit_chunks(items, fit, size):
            for i in range(0, len(items), size):
                group = items[i:i + size]
                if halt():
                    pending.extend(group)
                    continue
                tg = time.perf_counter()
                loss, params, _ = fit(ctx, [c[0] for c in group])
                n_rows = len(group) * (self.restarts if fit is _fit_nonlinear else 1)
                ctx.evaluations += n_rows
                if fit is _fit_linear:
                    ctx.linear_evals += len(group)
                else:
                    ctx.nonlinear_evals += n_rows
                now = state.clock(count_compile)
                m["timing"][fit.__name__] = m["timing"].get(fit.__name__, 0.0) + \
                    time.perf_counter() - tg
                for (tmpl, k, st), lo, p in zip(group, loss, params, strict=True):
                    lo = float(lo)
                    c = w[0] * st[0] + w[1] * st[1] + w[2] * st[2]  # C(rho), as Program's
                    scored.append(_Node(tmpl, p, lo, c, c + ctx.loss_weight * lo,
                                        lo <= ctx.screen, it, k))
                    m["found_at"].setdefault(k, now)

        lin, non = _partition(ctx, todo)
        fit_chunks(lin, _fit_linear, self.batch)
        n_dup, n_lin, budget = 0, len(lin), self.max_children - len(todo)
        # parents one at a time (best first), their closed-form children fitted at once: a
        # match stops the expansion (the other parents are expanded later, if still needed)
        for i, parent in enumerate(parents):
            if halt():
                m["pending_parents"] = parents[i:]
                break
            if budget <= 0:
                break
            new, d, cut = _expand(ctx, [parent], state.seen, budget, late=late)
            budget -= len(new)
            n_dup += d
            lin_p, non_p = _partition(ctx, new)
            non += non_p
            n_lin += len(lin_p)
            fit_chunks(lin_p, _fit_linear, self.batch)
            if cut:  # out of time mid-parent: it is expanded again (its rest) next time
                m["pending_parents"] = parents[i:]
                break
        ctx.duplicates += n_dup
        non = _cap_nonlinear(ctx, non, state.seen)
        if it <= self.defer_nonlinear:  # LM fits wait for the next closed forms
            non, m["backlog"] = m["backlog"], non
        else:
            non, m["backlog"] = m["backlog"] + non, []
        fit_chunks(non, _fit_nonlinear, max(1, self.batch // self.restarts))
        best = state.best
        for nd in scored:
            state.best_loss = min(state.best_loss, nd.loss)
            state.push(nd.cost, nd)
            if len(best) < ctx.k_best or nd.cost < best[-1].cost:
                best.append(nd)
                best.sort(key=lambda b: b.cost)
                del best[ctx.k_best:]
        # pop the next frontier; a matched program among the popped is verified and returned
        frontier, popped = [], []
        arch, expanded = m["archive"], m["expanded"]
        if self.diversity:
            for nd in scored:  # the archive: the lowest-loss program per (size, root) cell
                cell = _cell(nd)
                if cell not in arch or nd.loss < arch[cell].loss:
                    arch[cell] = nd

        def take(nd):
            """Verifies a screened match (True: found) or puts `nd` on the frontier."""
            if nd.matched and nd.key not in m["rejected"]:
                expr, loss_full, _ = _refit_full(ctx, nd.expr)
                if loss_full <= ctx.e_max:
                    expr, loss_full = _prune_matched(ctx, expr, loss_full)
                    state.found = score(ctx, ctx.program(expr), loss_full, True, nd.iteration)
                    m["found_at"]["__result__"] = m["found_at"].get(nd.key, 0.0)
                    return True
                m["rejected"].add(nd.key)
            frontier.append(nd.expr)
            popped.append(nd)
            if self.diversity:
                expanded.add(nd.key)
            return False
        while state.queue and len(frontier) < self.top_k:
            _, _, nd = heapq.heappop(state.queue)
            if self.diversity and nd.key in expanded:
                continue  # already expanded as an archive elite
            if take(nd):
                break
        if self.diversity and state.found is None:
            elites = sorted((nd for nd in arch.values() if nd.key not in expanded),
                            key=lambda nd: nd.loss)
            for nd in elites[:self.diversity]:
                if take(nd):
                    break
        m["frontier"] = frontier
        return (str(ctx.program(popped[0].expr)) if popped else "<none>",
                float(popped[0].loss) if popped else math.inf, n_lin + len(non),
                {"duplicates": n_dup, "linear": n_lin, "nonlinear": len(non)})

    def finish(self, state):
        ctx, m, found = state.ctx, state.memory, state.found
        if found is None:
            if not state.best:
                raise RuntimeError("induce_batched: nothing was evaluated (max_seconds too "
                                   "small?).")
            b = state.best[0]
            expr, loss_full, _ = _refit_full(ctx, b.expr)
            found = score(ctx, ctx.program(expr), loss_full, loss_full <= ctx.e_max,
                          b.iteration)
            m["found_at"]["__result__"] = m["found_at"].get(b.key, math.nan)
        state.history.update(
            found_seconds=m["found_at"]["__result__"], fit_seconds=dict(m["timing"]),
            compile_seconds=ctx.compile_seconds, total_duplicates=ctx.duplicates,
            linear_fits=ctx.linear_evals, nonlinear_fits=ctx.nonlinear_evals)
        return found, [b.scored(ctx) for b in state.best]

    @staticmethod
    def node_to_json(n) -> list:
        return [_ckpt.enc(n.template), [float(x) for x in n.params], n.loss, n.complexity,
                n.cost, bool(n.matched), n.iteration, n.key]

    @staticmethod
    def node_from_json(d) -> _Node:
        return _Node(_ckpt.dec(d[0]), d[1], *d[2:])

    best_to_json, best_from_json = node_to_json, node_from_json

    def memory_to_json(self, memory):
        out = {k: [enc(x) for x in memory[k]] for k, (enc, _) in _MEMORY.items()}
        return {**out, "rejected": sorted(memory["rejected"]), "found_at": memory["found_at"],
                "timing": memory["timing"], "expanded": sorted(memory["expanded"]),
                "archive": [[list(c), self.node_to_json(n)]
                            for c, n in memory["archive"].items()]}

    def memory_from_json(self, doc):
        out = {k: [dec(x) for x in doc[k]] for k, (_, dec) in _MEMORY.items()}
        return {**out, "rejected": set(doc["rejected"]), "found_at": doc["found_at"],
                "timing": doc["timing"], "expanded": set(doc.get("expanded", ())),
                "archive": {tuple(c): self.node_from_json(n)
                            for c, n in doc.get("archive", ())}}


@dataclasses.dataclass(frozen=True)
class BatchedSearch(_Batched):
    """Settings of `induce_batched`.

    Attributes:
      top_k: open-list programs expanded together per iteration.
      dedup: drop children equal (up to parameter values) to a program already evaluated.
      linear_fit: closed-form least squares for programs linear in their parameters (else
        every candidate gets the Levenberg-Marquardt fit).
      fit_points: subsample of time steps the search fits on (all of them when fewer).
      lm_steps: Levenberg-Marquardt steps for programs nonlinear in their parameters.
      lm_points: fit points the LM steps use (evenly spread over the `fit_points`; the fitted
        candidates are then scored on all `fit_points`).
      restarts: LM restarts for nonlinear programs (new parameters from 1, then N(0, 1);
        inherited ones warm-start from the parent's fitted values).
      max_children: most children evaluated per iteration (children of better parents first).
      max_nonlinear: most nonlinear children fitted per iteration (better parents first; the
        rest are dropped: LM costs ~10x a closed-form fit).
      wrap_partners: `"unary"`: the root is wrapped with leaves and unary subtrees;
        `"all"`: with every depth-1 subtree as well (larger expansions).
      penalty: loss charged per masked (out-of-domain) point, in units of RMS(target).
      batch: candidates per jitted call (padded; one compile per tape bucket).
      early_exit: children are fitted in chunks of `batch` (closed-form ones first, better
        parents first); once a child matches, the remaining chunks of the iteration are
        deferred (fitted next iteration only if the match fails its full-data check).
      host_basis: closed-form fits evaluate their basis functions in float64 numpy with every
        parameter-free subtree cached for the whole search (`LinearBasis`: no compile, each
        distinct subtree computed once); False: the jitted tape pass (`basis_values`).
      diversity: a quality-diversity archive keeps the lowest-loss program of each cell
        (expression size, root function); each iteration also expands the `diversity`
        lowest-loss elites not expanded yet, besides the `top_k` lowest-cost programs (0,
        the default: off), so a deep program that fits well is expanded before the cost
        order reaches it.
      power_law: the power law through the data (`log|y|` regressed on `log|x_i|`, exponents
        rounded to halves) is the first child fitted, before any expansion (see
        `_power_law_seeds`): laws that are products of powers are found at once.
      screen: a candidate whose search loss (float32 fits on the `fit_points`) is within
        max(e_max, screen x RMS(y)) is refitted in float64 on all points and matched against
        `e_max` there, so a tight `e_max` (exact recovery) does not depend on the float32
        fit reaching it.
      defer_nonlinear: the nonlinear children of the first `defer_nonlinear` iterations get
        their LM fits one iteration later, after the next iteration's closed-form children (a
        shallow law reachable with closed-form fits is found without waiting for LM; 0, the
        default: never). On the medium SRBench slice, 2 found mid-depth Feynman laws ~2x
        sooner but changed the search path enough to lose one Strogatz target in 20 s.
    """

    top_k: int = 8
    dedup: bool = True
    linear_fit: bool = True
    fit_points: int = 256
    lm_steps: int = 12
    lm_points: int = 64
    restarts: int = 2
    max_children: int = 6000
    max_nonlinear: int = 384
    wrap_partners: str = "unary"
    penalty: float = 10.0
    batch: int = 512
    early_exit: bool = True
    host_basis: bool = True
    defer_nonlinear: int = 0
    screen: float = 1e-3
    diversity: int = 0
    power_law: bool = True

    def __post_init__(self):
        w = "pm.BatchedSearch"
        for name, lo in (("top_k", 1), ("fit_points", 2), ("lm_steps", 1), ("lm_points", 2),
                         ("restarts", 1), ("max_children", 1), ("max_nonlinear", 0),
                         ("batch", 1), ("defer_nonlinear", 0), ("diversity", 0)):
            object.__setattr__(self, name, _v.check_int(w, name, getattr(self, name), min=lo))
        for name in ("dedup", "linear_fit", "early_exit", "host_basis", "power_law"):
            object.__setattr__(self, name, _v.check_bool(w, name, getattr(self, name)))
        object.__setattr__(self, "penalty", _v.check_float(w, "penalty", self.penalty, min=0.0))
        object.__setattr__(self, "screen", _v.check_float(w, "screen", self.screen, min=0.0))
        _v.check_choice(w, "wrap_partners", self.wrap_partners, ("unary", "all"))


def induce_batched(trace: Trace, spec: Spec, *, key: jax.Array,
                   config: BatchedSearch | None = None, max_iterations: int = 100,
                   max_seconds: float | None = None, verbose: bool = False,
                   count_compile: bool = True,
                   search_config: SearchConfig | None = None) -> InductionResult:
    """Induces a per-step law `y = f(x_1..x_n)` with the batched A* (see the module doc).

    The same as `pm.induce(trace, spec, search=config, config=search_config, ...)` (which
    also takes `checkpoint_dir`); `pm.SearchState` runs it one iteration at a time.

    Args:
      trace: per-step trace with scalar variables and one scalar action.
      spec: `pm.Spec(actions={"y": 1}, functions=pm.SR_FUNCTIONS, e_max=...)`; its
        `complexity_weights`, `e_max`, `loss_weight` are used (`loss_weight` None: 10 per
        percent of mean relative error).
      key: PRNG key (fit subsample, LM restarts).
      config: `BatchedSearch` settings.
      max_iterations: most iterations (each pops `top_k` programs).
      max_seconds: optional wall-time limit (checked between chunks of `config.batch` fits).
      verbose: one line per iteration.
      count_compile: whether JAX compiles of new tape shapes count towards `max_seconds` and
        `found_seconds` (False: both measure search time only, as after a warm-up that
        compiled every shape; the compile time is in `compile_seconds` either way).
      search_config: a `pm.SearchConfig`; this search uses its `max_size` and `k_best` and
        rejects the other fields (its own knobs are `config`'s).

    Returns:
      `pm.InductionResult`; `history` also holds per-iteration `duplicates`, `linear` and
      `nonlinear` fits, and `found_seconds` (when the returned structure was first
      evaluated); `evaluations` counts candidate fits (LM restarts included).

    Example:
      >>> spec = pm.Spec(actions={"y": 1}, functions=pm.SR_FUNCTIONS)
      >>> res = pm.induce_batched(trace, spec, key=jax.random.key(0), max_seconds=10)
      >>> print(res.program)   # (y (* 1.5 (* pr V)))
    """
    check_search_args("induce_batched", trace, spec, key=key, max_iterations=max_iterations,
                      max_seconds=max_seconds, verbose=verbose, config=search_config,
                      count_compile=count_compile)
    if config is not None and not isinstance(config, BatchedSearch):
        raise TypeError("induce_batched: `config` must be a pm.BatchedSearch.")
    return induce(trace, spec, key=key, search=config or BatchedSearch(), config=search_config,
                  max_iterations=max_iterations, max_seconds=max_seconds, verbose=verbose,
                  count_compile=count_compile)


EXACT_TOLERANCE = 1e-5  # regress's default e_max, x RMS(y): noise-free data, float32 inputs


def regress(X, y, *, key: jax.Array, functions=None, e_max: float | None = None,
            config: BatchedSearch | None = None, max_iterations: int | None = None,
            max_seconds: float | None = None, warmup: bool = False,
            output: str = "y") -> InductionResult:
    """Symbolic regression `y ~ f(X)` with `induce_batched` (a convenience wrapper).

    `matched=True` means the exact-recovery error test passed: after a float64 refit on all
    points, the mean absolute error is within `e_max`, by default `EXACT_TOLERANCE` (1e-5) x
    RMS(y), what an exact law reaches on noise-free data given in float32; an approximation
    (m0 + m0 v / c**2 for m0 / sqrt(1 - v**2 / c**2), R^2 0.9988) is not a match. For noisy
    data give `e_max` near the noise's mean absolute size.

    Args:
      X: dict name -> `[T]` values (1-D; a 2-D entry is refused: split its columns into
        named variables).
      y: `[T]` targets (1-D; for several targets call `regress` once per column).
      key: PRNG key.
      functions: the function set (a `pm.FunctionSet` or built-in names; default
        `pm.SR_FUNCTIONS`).
      e_max: match threshold on the mean absolute error (default `EXACT_TOLERANCE` x RMS(y)).
      config: `pm.BatchedSearch` settings.
      max_iterations: most iterations; None: 100 without `max_seconds`, else no limit (the
        time budget governs).
      max_seconds: wall-time budget of the search (checked between chunks of fits).
      warmup: compile the search's shapes first, outside the budget (their seconds are
        `history["warmup_seconds"]`), and count no compile time towards `max_seconds` or
        `found_seconds`; False: compiles met mid-search count (wall time). Either way
        `compile_seconds` reports the compiles met mid-search.
      output: the action name of the returned program.

    Example:
      >>> x = np.linspace(1, 5, 200)
      >>> res = pm.regress({"x": x}, 2.5 * np.sin(x), key=jax.random.key(0))
      >>> print(res.program, res.matched)   # (y (* 2.5 (sin x))) True
    """
    w = "pm.regress"
    if not isinstance(X, Mapping):
        _v.fail(w, "X", "a dict name -> [T] values (one entry per input variable)", X,
                exc=TypeError)
    if not X:
        _v.fail(w, "X", "a non-empty dict name -> [T] values", X)
    if np.ndim(y) == 2:
        raise ValueError(f"pm.regress: `y` must be an array of rank 1 (one target [T]), got "
                         f"shape {np.shape(y)}; regress each column on its own, e.g. "
                         f"[pm.regress(X, y[:, j], key=k) for j in range({np.shape(y)[1]})].")
    xs = {k: _v.check_array(w, f"X[{k!r}]", v, ndim=1) for k, v in X.items()}
    y = _v.check_array(w, "y", y, ndim=1)
    _v.check_same_length(w, **{f"X[{k!r}]": v for k, v in xs.items()}, y=y)
    _v.check_float(w, "e_max", e_max, min=0.0, min_open=True, allow_none=True)
    _v.check_int(w, "max_iterations", max_iterations, min=1, allow_none=True)
    _v.check_bool(w, "warmup", warmup)
    check_symbol(w, "output", output)
    if e_max is None:
        rms = float(np.sqrt(np.mean(np.asarray(y, np.float64) ** 2)))
        e_max = EXACT_TOLERANCE * (rms if rms > 0 else 1.0)
    if max_iterations is None:
        max_iterations = 100 if max_seconds is None else 2 ** 62
    trace = Trace(xs, [output] * len(y), y)
    spec = Spec(actions={output: 1}, functions=SR_FUNCTIONS if functions is None else functions,
                e_max=e_max)
    warm = 0.0
    if warmup:
        cfg = config if isinstance(config, BatchedSearch) else BatchedSearch()
        _check(trace, spec)
        warm = warm_up(_Ctx(trace, spec, cfg, key, SearchConfig()))
    res = induce_batched(trace, spec, key=key, config=config, max_iterations=max_iterations,
                         max_seconds=max_seconds, count_compile=not warmup)
    res.history["warmup_seconds"] = warm
    return res
