"""Learning the thesis model's rates (and the mixture's spread) from labelled demonstrations.

Letters: T fixations, K + 1 cut points.
"""

from __future__ import annotations

import numpy as np

from jaxabs.glide import _checks
from jaxabs.glide._segmentation import labels_from_cuts

__all__ = ["Rates", "fit_rates"]


class Rates(dict):
    """`fit_rates` result: `lambda_m`, `lambda_s`, `d_max`, `sigma` (a dict)."""


def fit_rates(fixations, labelled_segments, *, d_max: float | None = None) -> Rates:
    """Learns λ_m, λ_s (and D_max, the mixture spread σ) from labelled fixation programs.

    Args:
      fixations: `[T, 2]` array, or a list of them (several demonstrations).
      labelled_segments: `[T]` int segment index per fixation (even = action, odd = transition,
        as in `Segmentation.cuts`), or a list of them; or `[K+1]` cut points (detected by
        length `!= T`).
      d_max: fix D_max (e.g. the table diameter); default the largest observed consecutive
        distance.

    Returns:
      `Rates` with maximum-likelihood rates: `lambda_m = 1 / mean d` over pairs inside actions,
      `lambda_s = 1 / mean (D_max - d)` over pairs inside transitions (eq. 14-15), `d_max`,
      `mean_step_action`, `mean_step_transition` (the thesis's 0.81 / 6.29 cm) and `sigma`
      (robust per-axis spread of action fixations around their segment median).
    """
    fn = "fit_rates"
    if isinstance(fixations, (list, tuple)):
        if not isinstance(labelled_segments, (list, tuple)):
            raise TypeError(f"{fn}: `labelled_segments` must be a list like `fixations`, got "
                            f"{type(labelled_segments).__name__}.")
        fl, ll = list(fixations), list(labelled_segments)
    else:
        fl, ll = [fixations], [labelled_segments]
    if len(fl) != len(ll) or not fl:
        raise ValueError(f"{fn}: `fixations` and `labelled_segments` must be non-empty lists "
                         f"of the same length, got {len(fl)} and {len(ll)}.")
    if d_max is not None:
        d_max = _checks.real(fn, "d_max", d_max, positive=True)
    d_act, d_tr, dev = [], [], []
    for f, lab in zip(fl, ll, strict=True):
        f = _checks.array(fn, "fixations", f, shape="[T, 2]", last=2, min_len=2)
        lab = _checks.array(fn, "labelled_segments", lab, shape="[T]", integral=True,
                            dtype=np.int64)
        if lab.shape[0] != f.shape[0]:
            if lab[0] != 0 or lab[-1] != f.shape[0]:
                raise ValueError(f"{fn}: `labelled_segments` must be [T] = [{f.shape[0]}] "
                                 f"segment labels or [K+1] cuts from 0 to T, got "
                                 f"{lab.shape[0]} values {lab.tolist()[:8]}.")
            lab = labels_from_cuts(lab, f.shape[0])
        elif np.any(lab < 0):
            raise ValueError(f"{fn}: `labelled_segments` must be segment indices >= 0.")
        d = np.linalg.norm(np.diff(f, axis=0), axis=1)
        same = lab[1:] == lab[:-1]
        d_act.append(d[same & (lab[1:] % 2 == 0)])
        d_tr.append(d[same & (lab[1:] % 2 == 1)])
        for s in np.unique(lab[lab % 2 == 0]):
            pts = f[lab == s]
            dev.append(np.abs(pts - np.median(pts, axis=0)).ravel())
    da, dt = np.concatenate(d_act), np.concatenate(d_tr)
    if da.size == 0 or dt.size == 0:
        raise ValueError(f"{fn}: `labelled_segments` must give consecutive pairs inside both "
                         "an action (even label) and a transition (odd label).")
    if not da.mean() > 0:
        raise ValueError(f"{fn}: consecutive fixations inside actions never move (mean "
                         "distance 0): `lambda_m` would be infinite.")
    dm = d_max if d_max is not None else float(max(da.max(), dt.max()))
    dev_all = np.concatenate(dev)
    sigma = float(1.4826 * np.median(dev_all))
    return Rates(lambda_m=float(1.0 / da.mean()),
                 lambda_s=float(1.0 / max(np.mean(np.maximum(dm - dt, 0.0)), 1e-9)),
                 d_max=dm, mean_step_action=float(da.mean()),
                 mean_step_transition=float(dt.mean()), sigma=sigma)
