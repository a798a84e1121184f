"""Piece (a): demonstrations with symbols -> a pi-machine trace -> `pm.induce` -> a program.

The symbols are the true ones (`demonstrations["symbols"]`) or perceived ones (the joint
loop passes `symbols=`); each symbol column is one scalar memory variable, and every valid
step of every demonstration is one step of a per-step trace whose observed action is the
expert's.

Letters: N valid demonstration steps, d symbol columns, D action dimension.

References: thesis sec. 5.3-5.4 (traces, per-step programs, the search).
"""

from __future__ import annotations

from collections.abc import Sequence

import jax
import numpy as np

from jaxabs import _validate as _v
from jaxabs import pimachine as pm
from jaxabs.loop._demos import check_demonstrations, flatten

__all__ = ["LINEAR", "default_search", "default_variables", "to_trace", "induce", "linear_law"]

LINEAR = pm.function_set("+", "*")
"""The DSL of linear control laws, `+` and `*` (with `pm.BatchedSearch`'s closed-form fits a
law such as LQR's `u = -K s` is found in a few iterations)."""


def default_search() -> pm.BatchedSearch:
    """The loop's default search: batched, closed-form linear fits, the root wrapped with
    every depth-1 subtree (`(+ law (* k v))` adds one term per iteration), and only children
    linear in their parameters fitted (closed form, no Levenberg-Marquardt compile)."""
    return pm.BatchedSearch(wrap_partners="all", max_nonlinear=0)


def default_variables(d: int, prefix: str = "z") -> tuple[str, ...]:
    """`("z0", "z1", ...)`: one name per symbol column."""
    return tuple(f"{prefix}{i}" for i in range(d))


def _action(where: str, spec: pm.Spec) -> tuple[str, int]:
    if not isinstance(spec, pm.Spec):
        _v.fail(where, "spec", "a pm.Spec (e.g. pm.Spec(actions={'force': 1}, "
                "functions=loop.LINEAR))", spec, exc=TypeError)
    if spec.mode != "per_step" or len(spec.actions) != 1:
        _v.fail(where, "spec", "a per-step spec with one action (the expert's)",
                got=f"mode {spec.mode!r}, actions {dict(spec.actions)}")
    return next(iter(spec.actions.items()))


def _check_variables(where: str, variables, d: int) -> tuple[str, ...]:
    if variables is None:
        return default_variables(d)
    if isinstance(variables, (str, bytes)) or not isinstance(variables, Sequence):
        _v.fail(where, "variables", f"a sequence of {d} names (one per symbol column)",
                variables, exc=TypeError)
    variables = tuple(variables)
    if len(variables) != d:
        _v.fail(where, "variables", f"{d} names (one per symbol column)",
                got=f"{len(variables)} names")
    return variables


def to_trace(demonstrations, spec: pm.Spec, *, variables: Sequence[str] | None = None,
             symbols=None, max_steps: int | None = None) -> pm.Trace:
    """The demonstrations as a per-step `pm.Trace`: one scalar variable per symbol column.

    Args:
      demonstrations: the dict (see `loop.collect`); its `symbols` are used unless `symbols`
        is given.
      spec: the per-step spec with the expert's one action.
      variables: d names of the symbol columns (default `z0 ... z{d-1}`).
      symbols: `[D, T, d]` symbols to use instead (e.g. perceived ones).
      max_steps: subsample the valid steps evenly to at most this many.

    Returns:
      A `pm.Trace` of the N valid steps.
    """
    return _to_trace("loop.to_trace", demonstrations, spec, variables, symbols, max_steps)


def _to_trace(w, demonstrations, spec, variables, symbols, max_steps) -> pm.Trace:
    demos = check_demonstrations(w, demonstrations, need_symbols=symbols is None)
    name, dim = _action(w, spec)
    if symbols is not None:
        symbols = np.asarray(_v.check_array(w, "symbols", symbols, ndim=3))
        if symbols.shape[:2] != demos["mask"].shape:
            _v.fail(w, "symbols", f"an array [D, T, d] with D, T = {demos['mask'].shape}",
                    got=f"shape {symbols.shape}")
        demos = {**demos, "symbols": symbols}
    if max_steps is not None:
        max_steps = _v.check_int(w, "max_steps", max_steps, min=2)
    flat = flatten({k: demos[k] for k in ("symbols", "actions", "mask")}, max_steps=max_steps)
    sym, act = flat["symbols"], flat["actions"].reshape(len(flat["symbols"]), -1)
    if act.shape[1] != dim:
        _v.fail(w, "demonstrations['actions']", f"actions of dimension {dim} (spec.actions"
                f"[{name!r}])", got=f"dimension {act.shape[1]}")
    names = _check_variables(w, variables, sym.shape[1])
    return pm.Trace({n: sym[:, i] for i, n in enumerate(names)}, [name] * len(act), act)


def induce(demonstrations, spec: pm.Spec, *, key: jax.Array,
           variables: Sequence[str] | None = None, symbols=None, search=None,
           max_iterations: int = 30, max_seconds: float | None = 60.0,
           max_steps: int | None = 2000) -> pm.InductionResult:
    """Piece (a): a program explaining the expert's actions from the symbols.

    Args:
      demonstrations, spec, variables, symbols, max_steps: as `loop.to_trace`.
      key: PRNG key of the search.
      search: `pm.ThesisRules()` or `pm.BatchedSearch(...)` (default `loop.default_search()`).
      max_iterations, max_seconds: the search's limits.

    Returns:
      The `pm.InductionResult` (`.program` reads the variables named by `variables`).

    Example:
      >>> spec = pm.Spec(actions={"force": 1}, functions=loop.LINEAR)
      >>> res = loop.induce(demos, spec, key=key, variables=["x", "x_dot", "theta", "theta_dot"])
      >>> print(res.program)  # (force (+ (+ (* 30.74 theta) (* 7.07 theta_dot)) (+ x ...)))
    """
    w = "loop.induce"
    _v.check_key(w, "key", key)
    trace = _to_trace(w, demonstrations, spec, variables, symbols, max_steps)
    search = default_search() if search is None else search
    return pm.induce(trace, spec, key=key, search=search, max_iterations=max_iterations,
                     max_seconds=max_seconds)


def linear_law(trace: pm.Trace) -> pm.Program:
    """The least-squares affine law of a per-step scalar-action trace, as a program of
    `loop.LINEAR`: `(act (+ (+ (* k0 v0) (* k1 v1)) ... c))` over every scalar variable.

    The joint loop's fallback when the search's best program explains the expert worse
    (for instance a constant, which no gradient can train a perceptor through).
    """
    names = [n for n, v in trace.variables.items() if v.shape[1] == 1]
    if not names or trace.thetas.shape[1] != 1 or len(set(trace.actions)) != 1:
        _v.fail("loop.linear_law", "trace", "a per-step trace of one scalar action and "
                "scalar variables", trace)
    x = np.concatenate([trace.variables[n][:trace.length] for n in names], 1).astype(np.float64)
    x = np.concatenate([x, np.ones((len(x), 1))], 1)
    coef, *_ = np.linalg.lstsq(x, trace.thetas[:, 0].astype(np.float64), rcond=None)
    terms = [pm.Call("*", (pm.Param(float(c)), pm.Var(n)))
             for c, n in zip(coef[:-1], names, strict=True)] + [pm.Param(float(coef[-1]))]
    expr = terms[0]
    for t in terms[1:]:
        expr = pm.Call("+", (expr, t))
    return pm.Program(pm.Action(trace.actions[0], expr))
