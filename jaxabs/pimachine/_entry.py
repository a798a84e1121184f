"""Argument checks shared by the pi-machine's search entry points, and the match rule.

`check_search_args` validates what `pm.induce`, `pm.induce_batched` (and so `pm.regress`)
are given, through `jaxabs._validate`, before any work starts (the checkpoint directory
included). `supported_match` is the one place that decides whether a search may report
`matched=True`: the engine's flag must be backed by a finite error within a finite `e_max`.
"""

from __future__ import annotations

import math
from pathlib import Path

from jaxabs._validate import (
    check_bool,
    check_checkpoint_dir,
    check_float,
    check_int,
    check_key,
    fail,
)
from jaxabs.pimachine._trace import SearchConfig, Spec, Trace

__all__ = ["check_search_args", "supported_match"]

_REL_TOL = 1e-5  # float32 rounding of the engine's own comparison


def check_search_args(where: str, trace, spec, *, key, max_iterations, max_seconds=None,
                      verbose=False, config=None, checkpoint_dir=None, checkpoint_every=1,
                      count_compile=True) -> Path | None:
    """Validates a search's arguments; returns the checkpoint directory (created) or None."""
    if not isinstance(trace, Trace):
        fail(where, "trace", "a pm.Trace", trace, exc=TypeError)
    if not isinstance(spec, Spec):
        fail(where, "spec", "a pm.Spec", spec, exc=TypeError)
    check_key(where, "key", key)
    check_int(where, "max_iterations", max_iterations, min=1)
    check_float(where, "max_seconds", max_seconds, min=0.0, min_open=True, allow_none=True)
    check_bool(where, "verbose", verbose)
    check_bool(where, "count_compile", count_compile)
    if config is not None and not isinstance(config, SearchConfig):
        fail(where, "config", "a pm.SearchConfig or None", config, exc=TypeError)
    check_int(where, "checkpoint_every", checkpoint_every, min=1)
    return check_checkpoint_dir(where, "checkpoint_dir", checkpoint_dir)


def supported_match(flag, loss: float, e_max: float, *, count: int | None = None) -> bool:
    """Whether a search may report a match: its flag, backed by its own error test.

    Args:
      flag: the engine's match flag for the program.
      loss: the program's loss (per-step thesis search: the sum of `count` action errors;
        batched search: the mean error, `count=1`).
      e_max: the threshold used.
      count: the number of errors summed in `loss` (per-step modes); None (sequence mode,
        where every single error was compared): only finiteness is re-checked.

    Returns:
      True only if `flag` is set, `loss` and `e_max` are finite and, when `count` is given,
      the mean error `loss / count` is within `e_max`.
    """
    loss, e_max = float(loss), float(e_max)
    if not (bool(flag) and math.isfinite(loss) and math.isfinite(e_max) and e_max > 0):
        return False
    return count is None or loss / max(int(count), 1) <= e_max * (1 + _REL_TOL)
