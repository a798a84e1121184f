"""Classical eye-tracking baselines of the glide suite: I-DT fixation detection and dwell grouping.

I-DT (dispersion threshold identification, Salvucci & Goldberg 2000) groups consecutive gaze
samples whose dispersion `(max x - min x) + (max y - min y)` stays under a threshold for at
least a minimum duration. Dwells are runs of I-DT fixations on the same spot; the L longest
dwells, in temporal order, become the action segments of a plan with L actions.

Letters: T samples, L actions.
"""

from __future__ import annotations

import numpy as np

__all__ = ["idt_fixations", "dwell_segmentation"]


def _dispersion(p: np.ndarray) -> float:
    return float(np.ptp(p[:, 0]) + np.ptp(p[:, 1]))


def idt_fixations(points, *, max_dispersion: float, min_samples: int) -> list[tuple[int, int]]:
    """I-DT fixations as `[(start, end)]` sample ranges (end exclusive).

    Args:
      points: `[T, 2]` gaze (any unit, e.g. metres on the table).
      max_dispersion: dispersion threshold in the same unit.
      min_samples: minimum fixation duration in samples.
    """
    p = np.asarray(points, np.float64)
    if p.ndim != 2 or p.shape[1] != 2:
        raise ValueError(f"idt_fixations: `points` must be [T, 2], got {p.shape}.")
    if min_samples < 1:
        raise ValueError(f"idt_fixations: `min_samples` must be >= 1, got {min_samples}.")
    out = []
    i, t = 0, p.shape[0]
    while i + min_samples <= t:
        j = i + min_samples
        if _dispersion(p[i:j]) <= max_dispersion:
            while j < t and _dispersion(p[i:j + 1]) <= max_dispersion:
                j += 1
            out.append((i, j))
            i = j
        else:
            i += 1
    return out


def dwell_segmentation(points, num_actions: int, *, max_dispersion: float = 0.03,
                       min_samples: int = 6, merge_distance: float = 0.04,
                       max_gap: int = 10) -> np.ndarray:
    """`[2L]` cut points (the `Segmentation.cuts` layout) from I-DT dwells.

    Consecutive I-DT fixations closer than `merge_distance` (centroids) and separated by at
    most `max_gap` samples are merged into dwells; the `num_actions` longest dwells in temporal
    order are the actions (the longest is split in two while there are too few).
    """
    p = np.asarray(points, np.float64)
    fx = idt_fixations(p, max_dispersion=max_dispersion, min_samples=min_samples)
    dwells: list[list[int]] = []
    for a, b in fx:
        c = p[a:b].mean(0)
        if dwells:
            pa, pb = dwells[-1]
            if a - pb <= max_gap and np.linalg.norm(p[pa:pb].mean(0) - c) < merge_distance:
                dwells[-1][1] = b
                continue
        dwells.append([a, b])
    if not dwells:
        dwells = [[0, p.shape[0]]]
    while len(dwells) < num_actions:
        k = int(np.argmax([b - a for a, b in dwells]))
        a, b = dwells[k]
        m = (a + b) // 2
        dwells[k:k + 1] = [[a, max(m, a + 1)], [max(m, a + 1), max(b, m + 1)]]
    longest = sorted(np.argsort([-(b - a) for a, b in dwells], kind="stable")[:num_actions])
    sel = [dwells[i] for i in longest]
    cuts = [0]
    for k, (a, b) in enumerate(sel):
        if k > 0:
            cuts.append(max(a, cuts[-1]))
        cuts.append(max(b, cuts[-1]) if k < num_actions - 1 else p.shape[0])
    return np.asarray(cuts, np.int32)
