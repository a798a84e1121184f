"""The host-side evaluator: float64 numpy evaluation of expressions, with the validity flag.

One function application, `host_call`, is what every host path uses: `numpy_eval` (and so
`pm.domain_report`, `pm.domain_mask` and the batched search's float64 refits) and the
closed-form fits' cached basis functions (`LinearBasis`). A call evaluates the function's
`numpy_impl` in float64 and flags the points where it leaves its `Function.domain` or its
value is not finite or has magnitude >= 1e15 (as the interpreter's validity channel does);
flagged points get the protected value 0.

Letters: T points (time steps), d a value's dimension, W the padded width of a call.

References: thesis sec. 5.4.1 (program optimisation), eq. 55 (loss).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping

import numpy as np

from jaxabs.pimachine._dsl import Call, Param, Program, Var
from jaxabs.pimachine._functions import BUILTINS, Function, as_function_set

__all__ = ["host_call", "numpy_eval", "DomainReport", "domain_report", "domain_mask"]

BIG = 1e15


def host_call(f: Function, args: list[np.ndarray], rows: int) -> tuple[np.ndarray, np.ndarray]:
    """`(value [T, d] float64, ok [T] bool)` of `f` applied to `args` (each `[T, d_i]`)."""
    if f.arity == 0:
        val = np.broadcast_to(np.asarray(f.numpy_impl(), np.float64).reshape(1, -1), (rows, 1))
        return val, np.ones(rows, bool)
    with np.errstate(all="ignore"):
        val = np.asarray(f.numpy_impl(*args), np.float64)
        if val.ndim < 2:
            val = np.broadcast_to(val.reshape(1, -1), (rows, val.size))
        good = np.isfinite(val) & (np.abs(val) < BIG)
        if f.domain is not None:
            width = max(a.shape[1] for a in args)
            pad = [np.pad(a, ((0, 0), (0, width - a.shape[1]))) for a in args]
            dims = tuple(a.shape[1] for a in args)
            good &= np.asarray(f.domain(*pad, dims))[:, :val.shape[1]]
    ok = np.all(good, axis=-1)
    return np.where(ok[:, None], val, 0.0), ok


def _host_eval(node, mem: Mapping[str, np.ndarray], fs, rows: int, viol: dict):
    if isinstance(node, Var):
        if node.name not in mem:
            raise ValueError(f"numpy_eval: unknown variable {node.name!r}.")
        return mem[node.name], np.ones(rows, bool)
    if isinstance(node, Param):
        return np.broadcast_to(np.asarray(node.value, np.float64), (rows, node.dim)), \
            np.ones(rows, bool)
    if node.fn not in fs:
        raise ValueError(f"numpy_eval: function {node.fn!r} is not in the function set.")
    parts = [_host_eval(a, mem, fs, rows, viol) for a in node.args]
    val, here = host_call(fs[node.fn], [p[0] for p in parts], rows)
    if not np.all(here):
        viol[node.fn] = viol.get(node.fn, 0) + int(np.sum(~here))
    for _, ok in parts:
        here = here & ok
    return val, here


def _eval(node, variables, functions):
    if isinstance(node, Program):
        if node.mode != "per_step":
            raise ValueError("numpy_eval: needs a per-step program.")
        node = node.root.arg
    elif hasattr(node, "arg") and not isinstance(node, Call):
        node = node.arg
    fs = BUILTINS if functions is None else as_function_set(functions, "numpy_eval")
    mem = {k: np.asarray(v, np.float64).reshape(len(v), -1) for k, v in variables.items()}
    rows = len(next(iter(mem.values())))
    viol: dict[str, int] = {}
    value, ok = _host_eval(node, mem, fs, rows, viol)
    return np.asarray(value), ok, viol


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
    value, ok, _ = _eval(node, variables, functions)
    return value, ok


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
    _, ok, viol = _eval(program, trace.variables, functions)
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
