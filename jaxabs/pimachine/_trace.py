"""Observation traces and induction specifications (thesis sec. 5.3, eq. 55 and 58).

Letters: T time steps (observed actions), d a variable's dimension, D the action parameter
dimension.
"""

from __future__ import annotations

import dataclasses
import re
from collections.abc import Callable, Mapping, Sequence

import numpy as np

from jaxabs._validate import check_bool, check_float, check_int
from jaxabs.pimachine._functions import (
    KEYWORDS,
    NUMBER,
    THESIS_FUNCTIONS,
    FunctionSet,
    as_function_set,
)

__all__ = ["Trace", "Spec", "SearchConfig"]

_SYMBOL = re.compile(r"[^\s()\[\]]+")


def _as_float_array(value, what: str) -> np.ndarray:
    try:
        return np.asarray(value, dtype=np.float32)
    except (TypeError, ValueError) as e:
        raise TypeError(f"Trace: {what} must be a numeric array, got "
                        f"{type(value).__name__} ({e}).") from None


class Trace:
    """An observation trace: memory variables per step and the observed actions.

    Args:
      variables: name -> array `[T, d]` (or `[T]` for d = 1): the state symbols at each step.
        In sequence mode, step k's memory is what statement k reads.
      actions: the `T` observed action names.
      thetas: `[T, D]` (or `[T]`) observed action parameters; D is the largest action dimension
        (shorter action parameters are zero-padded).

    Example:
      >>> tr = Trace({"x": np.ones((100, 1))}, ["accel"] * 100, np.zeros((100, 1)))
    """

    def __init__(self, variables: Mapping[str, np.ndarray], actions: Sequence[str],
                 thetas: np.ndarray):
        if not isinstance(variables, Mapping) or not variables:
            raise TypeError("Trace: `variables` must be a non-empty dict name -> array [T, d].")
        vs = {}
        for name, v in variables.items():
            if not isinstance(name, str):
                raise TypeError(f"Trace: variable names must be str, got {name!r}.")
            if not _SYMBOL.fullmatch(name) or NUMBER.fullmatch(name) or name in KEYWORDS:
                raise ValueError(f"Trace: variable name {name!r} cannot appear in a program "
                                 "(expected a symbol without spaces or brackets that is not a "
                                 "number or a keyword).")
            a = _as_float_array(v, f"variable {name!r}")
            if a.ndim == 1:
                a = a[:, None]
            if a.ndim != 2:
                raise ValueError(f"Trace: variable {name!r} must be [T, d], got shape {a.shape}.")
            vs[name] = a
        lengths = {a.shape[0] for a in vs.values()}
        if len(lengths) != 1:
            raise ValueError(f"Trace: `variables` have different lengths {sorted(lengths)}.")
        if isinstance(actions, str):
            raise TypeError("Trace: `actions` must be a sequence of action names, not a str.")
        actions = list(actions)
        if not actions:
            raise ValueError("Trace: `actions` must hold at least one observed action, got none.")
        bad = [a for a in actions if not isinstance(a, str)]
        if bad:
            raise TypeError(f"Trace: `actions` must be action names (str), got {bad[0]!r} of "
                            f"type {type(bad[0]).__name__}.")
        th = _as_float_array(thetas, "`thetas`")
        if th.ndim == 1:
            th = th[:, None]
        if th.ndim != 2:
            raise ValueError(f"Trace: `thetas` must be [T, D], got shape {th.shape}.")
        if th.shape[0] != len(actions):
            raise ValueError(f"Trace: `thetas` has {th.shape[0]} rows but `actions` has "
                             f"{len(actions)} entries.")
        (t_mem,) = lengths
        if t_mem < len(actions):
            raise ValueError(f"Trace: memory has {t_mem} steps, fewer than the "
                             f"{len(actions)} actions.")
        if not np.all(np.isfinite(th)) or not all(np.all(np.isfinite(a)) for a in vs.values()):
            raise ValueError("Trace: `variables` and `thetas` must be finite.")
        self.variables = vs
        self.actions = actions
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
        if not isinstance(self.actions, Mapping) or not self.actions:
            raise TypeError("Spec: `actions` must be a non-empty dict name -> dimension.")
        acts = {}
        for k, d in self.actions.items():
            if not isinstance(k, str) or isinstance(d, bool) \
                    or not isinstance(d, (int, np.integer)) or int(d) < 1:
                raise ValueError(f"Spec: `actions` entry {k!r}: {d!r} must map a name to a "
                                 "positive dimension.")
            acts[k] = int(d)
        object.__setattr__(self, "actions", acts)
        object.__setattr__(self, "functions", as_function_set(self.functions, "Spec"))
        if self.mode not in ("per_step", "sequence"):
            raise ValueError(f"Spec: `mode` must be 'per_step' or 'sequence', got {self.mode!r}.")
        if isinstance(self.action_error, str) and self.action_error not in ("l2", "sq"):
            raise ValueError(f"Spec: `action_error` must be 'l2', 'sq' or a callable, got "
                             f"{self.action_error!r}.")
        if isinstance(self.length_error, str) and self.length_error not in ("none", "sq"):
            raise ValueError(f"Spec: `length_error` must be None, 'none', 'sq' or a callable, "
                             f"got {self.length_error!r}.")
        if self.e_max is not None and not self.e_max > 0:
            raise ValueError(f"Spec: `e_max` must be positive, got {self.e_max}.")
        if self.d_max is not None and not (np.isfinite(self.d_max) and self.d_max > 0):
            raise ValueError(f"Spec: `d_max` must be positive and finite, got {self.d_max}.")
        check_float("Spec", "loss_weight", self.loss_weight, min=0.0, min_open=True,
                    allow_none=True)
        object.__setattr__(self, "complexity_weights",
                           tuple(float(w) for w in self.complexity_weights))
        if len(self.complexity_weights) != 3:
            raise ValueError("Spec: `complexity_weights` needs 3 weights (depth, params, vars).")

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
        for name in ("restarts", "steps", "max_size", "batch_size", "k_best"):
            check_int(w, name, getattr(self, name), min=1, allow_none=True)
        check_float(w, "learning_rate", self.learning_rate, min=0.0, min_open=True,
                    allow_none=True)
        check_float(w, "inherited_lr", self.inherited_lr, min=0.0, allow_none=True)
        check_float(w, "snap_fraction", self.snap_fraction, min=0.0, max=1.0, allow_none=True)
        for name in ("reuse", "abstraction"):
            if getattr(self, name) is not None:
                check_bool(w, name, getattr(self, name))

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
