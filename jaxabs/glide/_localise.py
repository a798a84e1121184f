"""Item-of-interest localisation (thesis 3.4.3.4, Alg. 1 step 4).

Letters: T fixations, L actions.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from jaxabs.glide import _checks
from jaxabs.glide._planner import location_group
from jaxabs.glide._segmentation import check_covers

__all__ = ["localise", "fit_diagonal_normal"]


def fit_diagonal_normal(points, *, robust: bool = False, min_var: float = 1e-8):
    """Maximum-likelihood diagonal Gaussian of `[n, 2]` points -> `(mean [2], cov [2, 2])`.

    With `robust`, the mean is the coordinate-wise median and the variances come from the
    median absolute deviation (resistant to glances and tracker jumps).
    """
    fn = "fit_diagonal_normal"
    p = _checks.array(fn, "points", points, shape="[n>0, 2]", last=2)
    if not isinstance(robust, (bool, np.bool_)):
        raise TypeError(f"{fn}: `robust` must be a bool, got {type(robust).__name__}.")
    min_var = _checks.real(fn, "min_var", min_var, positive=True)
    if robust:
        mu = np.median(p, axis=0)
        var = (1.4826 * np.median(np.abs(p - mu), axis=0)) ** 2
    else:
        mu = p.mean(0)
        var = p.var(0)
    return mu, np.diag(np.maximum(var, min_var))


def localise(fixations, segmentation, *, group: Callable[[str], str] | None = location_group,
             robust: bool = False) -> dict:
    """Fits a diagonal Gaussian per location symbol from its action segments.

    Args:
      fixations: `[T, 2]` the fixations that were segmented (finite).
      segmentation: a `Segmentation` of these T fixations (its chosen plan and cuts; its
        last cut must be T, else `ValueError`).
      group: maps a location symbol to the physical item it names; segments of symbols with the
        same item are combined (the 5 `place` steps give the building area, thesis Fig. 18).
        Both the symbol itself and its group get an entry. `None` keeps symbols separate.
      robust: median / MAD instead of the mean / variance (beyond the thesis).

    Returns:
      `{location_symbol: (mean [2], cov [2, 2])}`.

    References: thesis 3.4.3.4, Alg. 1 lines 26-29.
    """
    f = _checks.array("localise", "fixations", fixations, shape="[T, 2]", last=2)
    check_covers("localise", segmentation, f.shape[0])
    if group is not None and not callable(group):
        raise TypeError(f"localise: `group` must be callable or None, got "
                        f"{type(group).__name__}.")
    if not isinstance(robust, (bool, np.bool_)):
        raise TypeError(f"localise: `robust` must be a bool, got {type(robust).__name__}.")
    by_symbol: dict[str, list[np.ndarray]] = {}
    by_group: dict[str, list[np.ndarray]] = {}
    for (_, _, loc), a, b in segmentation.action_segments():
        pts = f[a:b]
        if pts.shape[0] == 0:
            continue
        by_symbol.setdefault(loc, []).append(pts)
        if group is not None:
            by_group.setdefault(group(loc), []).append(pts)
    out = {s: fit_diagonal_normal(np.concatenate(v), robust=robust) for s, v in by_symbol.items()}
    for g, v in by_group.items():
        if g not in by_symbol or len(v) > len(by_symbol[g]):
            out[g] = fit_diagonal_normal(np.concatenate(v), robust=robust)
    return out
