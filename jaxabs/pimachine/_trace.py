"""Observation traces and induction specifications (thesis sec. 5.3, eq. 55 and 58).

Letters: T time steps (observed actions), d a variable's dimension, D the action parameter
dimension.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Iterable, Mapping, Sequence

import numpy as np

from jaxabs._validate import (
    check_array,
    check_bool,
    check_choice,
    check_float,
    check_int,
    check_same_length,
    fail,
)
from jaxabs.pimachine._dsl import check_symbol
from jaxabs.pimachine._functions import BUILTINS, THESIS_FUNCTIONS, FunctionSet, as_function_set

__all__ = ["Trace", "Spec", "SearchConfig"]

_T = "pm.Trace"


def _as_trace_array(name: str, value) -> np.ndarray:
    """A finite real `[T, d]` (or `[T]`) array as float32; complex, bool, str, NaN/inf,
    zero-width axes and values beyond float32's range are refused, naming the argument."""
    a = check_array(_T, name, value, ndim=(1, 2), kind="number")
    with np.errstate(over="ignore"):
        out = np.asarray(a, dtype=np.float32)
    if not np.all(np.isfinite(out)):
        fail(_T, name, "values within float32's range (|x| < 3.4e38)",
             got="values that overflow float32")
    return out[:, None] if out.ndim == 1 else out


class Trace:
    """An observation trace: memory variables per step and the observed actions.

    Args:
      variables: name -> array `[T, d]` (or `[T]` for d = 1): the state symbols at each step.
        In sequence mode, step k's memory is what statement k reads. Names must print and
        parse back (`pm.parse`): a token without whitespace or brackets that is not a number
        or a keyword (`do`, `let`).
      actions: the `T` observed action names (same rule as variable names).
      thetas: `[T, D]` (or `[T]`) observed action parameters; D is the largest action dimension
        (shorter action parameters are zero-padded).

    Every array must be real (float or int; complex is refused, never truncated), finite and
    without zero-width axes; the variables share one length T >= len(actions).

    Example:
      >>> tr = Trace({"x": np.ones((100, 1))}, ["accel"] * 100, np.zeros((100, 1)))
    """

    def __init__(self, variables: Mapping[str, np.ndarray], actions: Sequence[str],
                 thetas: np.ndarray):
        if not isinstance(variables, Mapping):
            fail(_T, "variables", "a dict name -> array [T, d]", variables, exc=TypeError)
        if not variables:
            fail(_T, "variables", "a non-empty dict name -> array [T, d]", variables)
        vs = {}
        for name, v in variables.items():
            check_symbol(_T, "variables", name)
            vs[name] = _as_trace_array(f"variables[{name!r}]", v)
        check_same_length(_T, **{f"variables[{k!r}]": v for k, v in vs.items()})
        if isinstance(actions, (str, bytes)) or not isinstance(actions, Iterable):
            fail(_T, "actions", "a sequence of action names", actions, exc=TypeError)
        actions = list(actions)
        if not actions:
            fail(_T, "actions", "a non-empty sequence of action names", got="none")
        for i, a in enumerate(actions):
            if not isinstance(a, str) or a not in actions[:i]:
                check_symbol(_T, f"actions[{i}]", a)
        th = _as_trace_array("thetas", thetas)
        if th.shape[0] != len(actions):
            fail(_T, "thetas", f"an array with one row per action ({len(actions)} rows)",
                 got=f"{th.shape[0]} rows")
        t_mem = next(iter(vs.values())).shape[0]
        if t_mem < len(actions):
            fail(_T, "variables", f"as long as `actions` (at least {len(actions)} steps)",
                 got=f"{t_mem} steps")
        self.variables = vs
        self.actions = [str(a) for a in actions]
        self.thetas = th

    @property
    def length(self) -> int:
        return len(self.actions)

    @property
    def var_dims(self) -> dict[str, int]:
        return {k: int(v.shape[1]) for k, v in self.variables.items()}

    def d_max(self) -> float:
        """The largest distance between values in memory (default mismatch error, eq. 58)."""
        best = 0.0
        by_dim: dict[int, list[np.ndarray]] = {}
        for v in self.variables.values():
            by_dim.setdefault(v.shape[1], []).append(v)
        for vals in by_dim.values():
            pts = np.concatenate(vals, 0).astype(np.float64)
            lo, hi = pts.min(0), pts.max(0)
            best = max(best, float(np.linalg.norm(hi - lo)))  # bounding-box diagonal
        return best if best > 0 else 1.0

    def __repr__(self) -> str:
        dims = ", ".join(f"{k}: {v.shape[1]}" for k, v in self.variables.items())
        return f"Trace(T={self.length}, variables={{{dims}}}, D={self.thetas.shape[1]})"


@dataclasses.dataclass(frozen=True)
class Spec:
    """What programs may use and when two traces are similar (eq. 55).

    Attributes:
      actions: action name -> parameter dimension, e.g. `{"accel": 1}`.
      functions: the function set programs may use: a `pm.FunctionSet` (`pm.THESIS_FUNCTIONS`,
        the default; `pm.SR_FUNCTIONS`; `pm.THESIS_FUNCTIONS.extend(my_fn)`) or built-in
        names; stored as a `pm.FunctionSet`.
      mode: `"per_step"` (the program emits one action per time step, from that step's memory)
        or `"sequence"` (the program is `(do ...)`, statement k reads memory at step k).
      action_error: `"l2"` (||theta_hat - theta||_2, `d_max` if the action differs; the
        default), `"sq"` (squared L2) or a JAX-traceable callable
        `(theta_hat [..., W], theta [..., W], match [...] bool, d_max) -> [...]`.
      length_error: `None` (mode default: none for per_step, `"sq"` = (T' - T)^2 for sequence,
        eq. 58), `"none"`, `"sq"` or a callable `(T' , T) -> scalar` (jnp, float32).
      e_max: match threshold. per_step: the mean action error; sequence: every action's error
        (execution terminates at the first action above it). `None`: 1% of the RMS of the
        observed parameters (per_step) or 5% of `d_max` (sequence).
      d_max: mismatch error; `None`: the largest distance between values in the trace's memory.
      complexity_weights: weights of (depth, #params, #variables) in C(rho) (sec. 5.4.3.1).
      loss_weight: weight of L in the A* priority f = C + loss_weight * L. `None`: 1 in
        sequence mode (eq. 56 as in the thesis) and 1000 / (T * RMS(theta)) in per-step mode,
        i.e. 10 units of f per percent of mean relative action error. Eq. 56 with weight 1 adds
        L in the trace's units (a sum over T steps), which makes the search depend on the
        units; the default is what weight 1 gives for a 100-step trace with RMS(theta) = 10.

    The search's own settings (restarts, optimiser steps, batch sizes, ...) are not part of
    the problem: they are a `pm.SearchConfig`, given to `pm.induce(..., config=...)`.
    """

    actions: Mapping[str, int]
    functions: FunctionSet = THESIS_FUNCTIONS
    mode: str = "per_step"
    action_error: str | Callable = "l2"
    length_error: str | Callable | None = None
    e_max: float | None = None
    d_max: float | None = None
    complexity_weights: tuple[float, float, float] = (10.0, 5.0, 1.0)
    loss_weight: float | None = None

    def __post_init__(self):
        w = "pm.Spec"
        if not isinstance(self.actions, Mapping):
            fail(w, "actions", "a dict action name -> dimension", self.actions, exc=TypeError)
        if not self.actions:
            fail(w, "actions", "a non-empty dict action name -> dimension", self.actions)
        object.__setattr__(self, "functions", as_function_set(self.functions, "Spec"))
        reserved = (*BUILTINS, *self.functions)  # `(sin x)` would parse as a call
        acts = {}
        for k, d in self.actions.items():
            check_symbol(w, "actions", k, reserved=reserved)
            acts[k] = check_int(w, f"actions[{k!r}]", d, min=1)
        object.__setattr__(self, "actions", acts)
        check_choice(w, "mode", self.mode, ("per_step", "sequence"))
        if not callable(self.action_error):
            check_choice(w, "action_error", self.action_error, ("l2", "sq"))
        if self.length_error is not None and not callable(self.length_error):
            check_choice(w, "length_error", self.length_error, ("none", "sq"))
        check_float(w, "e_max", self.e_max, min=0.0, min_open=True, allow_none=True)
        check_float(w, "d_max", self.d_max, min=0.0, min_open=True, allow_none=True)
        check_float(w, "loss_weight", self.loss_weight, min=0.0, min_open=True,
                    allow_none=True)
        cw = self.complexity_weights
        if isinstance(cw, (str, bytes)) or not isinstance(cw, Iterable):
            fail(w, "complexity_weights", "3 weights (depth, params, vars)", cw, exc=TypeError)
        cw = tuple(cw)
        if len(cw) != 3:
            fail(w, "complexity_weights", "3 weights (depth, params, vars)", cw)
        object.__setattr__(self, "complexity_weights", tuple(
            check_float(w, f"complexity_weights[{i}]", x, min=0.0) for i, x in enumerate(cw)))

    def __hash__(self):
        return hash((tuple(self.actions.items()), self.functions, self.mode))

    @property
    def resolved_length_error(self):
        if self.length_error is None:
            return "sq" if self.mode == "sequence" else "none"
        return self.length_error

    def resolve_loss_weight(self, trace: Trace) -> float:
        if self.loss_weight is not None:
            return float(self.loss_weight)
        if self.mode == "sequence":
            return 1.0
        rms = float(np.sqrt(np.mean(np.sum(trace.thetas.astype(np.float64) ** 2, -1))))
        return 1000.0 / (trace.length * (rms if rms > 0 else 1.0))

    def resolve_e_max(self, trace: Trace) -> float:
        if self.e_max is not None:
            return float(self.e_max)
        if self.mode == "sequence":
            return 0.05 * self.resolve_d_max(trace)
        rms = float(np.sqrt(np.mean(np.sum(trace.thetas.astype(np.float64) ** 2, -1))))
        return 0.01 * (rms if rms > 0 else 1.0)

    def resolve_d_max(self, trace: Trace) -> float:
        return float(self.d_max) if self.d_max is not None else trace.d_max()


@dataclasses.dataclass(frozen=True)
class SearchConfig:
    """Settings of a search (not of the problem): `pm.induce(..., config=SearchConfig(...))`.

    `None` is the engine's default. Every engine honours every field it is given or rejects
    it with a `ValueError` naming it: the thesis's rules (`pm.ThesisRules`) use them all; the
    batched closed-form search (`pm.BatchedSearch`) uses `max_size` and `k_best` and has its
    own knobs for the rest.

    Attributes:
      restarts: optimisation restarts per candidate (new variable leaves cycle over the
        compatible variables across restarts; new parameters are drawn from N(0, 0.1));
        default 8.
      steps: AdaGrad steps per candidate optimisation (default 200 per-step, 100 sequence).
      learning_rate: AdaGrad learning rate of new parameters (decays 100x over `steps`;
        default 5.0).
      inherited_lr: learning-rate factor for parameters inherited from the parent (default
        0.3 per-step, 0.01 in sequence mode where earlier statements already match).
      max_size: largest program proposed, in expression nodes (default 15: tapes within 16).
      batch_size: candidates x restarts per jitted call (default 128); an expansion is
        padded to a multiple of it, so a search compiles once per tape bucket.
      snap_fraction: fraction of the steps during which variable leaves are free temporary
        parameters snapped to the nearest memory variable (sec. 5.4.2; default 0.25).
      k_best: how many best programs to keep (default 3).
      reuse: offer "reuse a bound parameter" proposals (Fig. 43's `let` relation; default on).
      abstraction: sequence mode: once a program matches, try replacing all absolute
        parameters of one action by relations to one shared parameter, and keep it if it
        still matches at lower total cost (default on).
    """

    restarts: int | None = None
    steps: int | None = None
    learning_rate: float | None = None
    inherited_lr: float | None = None
    max_size: int | None = None
    batch_size: int | None = None
    snap_fraction: float | None = None
    k_best: int | None = None
    reuse: bool | None = None
    abstraction: bool | None = None

    def __post_init__(self):
        w = "pm.SearchConfig"
        checked = {name: check_int(w, name, getattr(self, name), min=1, allow_none=True)
                   for name in ("restarts", "steps", "max_size", "batch_size", "k_best")}
        checked["learning_rate"] = check_float(w, "learning_rate", self.learning_rate, min=0.0,
                                               min_open=True, allow_none=True)
        checked["inherited_lr"] = check_float(w, "inherited_lr", self.inherited_lr, min=0.0,
                                              allow_none=True)
        checked["snap_fraction"] = check_float(w, "snap_fraction", self.snap_fraction,
                                               min=0.0, max=1.0, allow_none=True)
        for name in ("reuse", "abstraction"):
            if getattr(self, name) is not None:
                checked[name] = check_bool(w, name, getattr(self, name))
        for name, value in checked.items():  # plain Python numbers (np.int64(3) -> 3)
            object.__setattr__(self, name, value)

    def given(self) -> tuple[str, ...]:
        """The fields set (not None)."""
        return tuple(f.name for f in dataclasses.fields(self) if getattr(self, f.name) is not None)

    def resolve(self, mode: str) -> SearchConfig:
        """Every field filled: the thesis engine's defaults for `mode` where None."""
        seq = mode == "sequence"
        defaults = dict(restarts=8, steps=100 if seq else 200, learning_rate=5.0,
                        inherited_lr=0.01 if seq else 0.3, max_size=15, batch_size=128,
                        snap_fraction=0.25, k_best=3, reuse=True, abstraction=True)
        return dataclasses.replace(self, **{k: v for k, v in defaults.items()
                                            if getattr(self, k) is None})

    def reject(self, where: str, used: tuple[str, ...], hint: str = "") -> None:
        """Raises ValueError naming the given fields an engine does not use."""
        unused = [n for n in self.given() if n not in used]
        if unused:
            raise ValueError(f"{where}: this search does not use `config` field(s) "
                             f"{', '.join(unused)} (it uses {', '.join(used)}){hint}.")
