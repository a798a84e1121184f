"""A better-specified model of fixation programs, inferred by DP inside a hard EM (not in the
thesis).

Fixations of an action segment are a mixture of a Gaussian around the item's location (one
location per action), glances to the other items and uniform tracker outliers; transition
fixations are uniform over the table. Initialised plan-free: fixation-density modes
(`density_peaks`) are candidate item locations and a first DP lets each action take its best
candidate; then `iterations` rounds of exact DP segmentation and location updates.

It is the default of `infer_segments`: the only model whose posterior puts the boundaries where
they are (glide quick suite, 30 cubes, parallax-corrected localisation: 100% of cubes within
10 cm, median error 1.6 cm; the thesis model's actual posterior, by `"is-dp"` or `"dp"`, 57-60%,
because its consecutive-distance likelihood scores wrong segmentations above the true one).

Lengths are in metres (`MixtureConfig`). Letters: T fixations, L actions, K = 2L - 1
segments, G items, P candidate peaks.
"""

from __future__ import annotations

import dataclasses
import functools

import jax
import jax.numpy as jnp
import numpy as np

from jaxabs.glide import _checks, _dp, _infer_dp
from jaxabs.glide._segmentation import MixtureFit, Problem, Segmentation

__all__ = ["MixtureConfig", "density_peaks", "segment_mixture"]

_MAX_BINS = 2048  # histogram side of `density_peaks` (20 m at the default 1 cm bins)


@dataclasses.dataclass(frozen=True)
class MixtureConfig:
    """The better-specified action-segment model (lengths in metres).

    Attributes:
      sigma: spread of fixations around an item (per axis).
      glance_weight: weight of glances to other items inside an action.
      glance_sigma: spread of a glance around the other item.
      lookahead: share of the glance weight on the next action's item (look-ahead glances).
      outlier_weight: weight of uniform tracker outliers.
      table_area: area over which outliers and transitions are uniform (m^2).
      iterations: hard-EM rounds (DP segmentation, then item locations).
      num_peaks: candidate item locations (fixation-density modes) for the initialisation.
    """

    sigma: float = 0.015
    glance_weight: float = 0.15
    glance_sigma: float = 0.03
    outlier_weight: float = 0.05
    table_area: float = float(np.pi * 0.6 ** 2)
    iterations: int = 3
    lookahead: float = 0.8
    num_peaks: int = 24

    def __post_init__(self):
        fn = "MixtureConfig"
        for name in ("sigma", "glance_sigma", "table_area"):
            _checks.real(fn, name, getattr(self, name), positive=True)
        for name in ("glance_weight", "outlier_weight", "lookahead"):
            _checks.real(fn, name, getattr(self, name), lo=0.0, hi=1.0)
        for name in ("glance_weight", "outlier_weight"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{fn}: `{name}` must be in (0, 1), got {getattr(self, name)}.")
        if self.lookahead >= 1.0:
            raise ValueError(f"{fn}: `lookahead` must be in [0, 1), got {self.lookahead}.")
        if not self.glance_weight + self.outlier_weight < 1.0:
            raise ValueError(f"{fn}: `glance_weight + outlier_weight` must be < 1 (the rest is "
                             f"the item's own weight), got {self.glance_weight} + "
                             f"{self.outlier_weight}.")
        _checks.integer(fn, "iterations", self.iterations, lo=0, hi=1000)
        _checks.integer(fn, "num_peaks", self.num_peaks, lo=1, hi=10_000)


def _mixture_scores(fix, t_eff, locs, item_of_action, k, cfg: MixtureConfig, prefix):
    """SegmentScores of the mixture model for K = 2L - 1 segments and `[G, 2]` locations."""
    dtype = fix.dtype
    g = locs.shape[0]
    d2 = jnp.sum((fix[:, None, :] - locs[None, :, :]) ** 2, axis=-1)             # [T, G]
    s2, sg2 = cfg.sigma ** 2, cfg.glance_sigma ** 2
    log_main = -jnp.log(2 * jnp.pi * s2) - d2 / (2 * s2)                        # [T, G]
    log_gl_each = -jnp.log(2 * jnp.pi * sg2) - d2 / (2 * sg2)                   # [T, G]
    log_out = -jnp.log(cfg.table_area)
    w_main = 1.0 - cfg.glance_weight - cfg.outlier_weight
    n_act = item_of_action.shape[0]
    own = jax.nn.one_hot(item_of_action, g, dtype=dtype)                        # [L, G]
    other = 1.0 - own
    # log mean over the other items of the glance density: [T, L]
    lg = jax.nn.logsumexp(log_gl_each[:, None, :] + jnp.log(other[None] + 1e-38), axis=-1)
    lg = lg - jnp.log(jnp.maximum(jnp.sum(other, axis=-1), 1.0))[None, :]
    # look-ahead glances go mostly to the next action's item (thesis 3.5.1 discussion)
    nxt = jnp.minimum(jnp.arange(n_act) + 1, n_act - 1)
    has_next = (jnp.arange(n_act) + 1 < n_act) & (item_of_action[nxt] != item_of_action)
    log_next = log_gl_each[:, item_of_action[nxt]]                              # [T, L]
    lg = jnp.where(has_next[None, :],
                   jnp.logaddexp(jnp.log(cfg.lookahead) + log_next,
                                 jnp.log1p(-cfg.lookahead) + lg), lg)
    lm = log_main @ own.T                                                       # [T, L]
    comps = jnp.stack([jnp.log(w_main) + lm, jnp.log(cfg.glance_weight) + lg,
                       jnp.broadcast_to(jnp.log(cfg.outlier_weight) + log_out, lm.shape)])
    log_act = jax.nn.logsumexp(comps, axis=0)                                   # [T, L]
    valid = (jnp.arange(fix.shape[0]) < t_eff)[:, None]
    log_act = jnp.where(valid, log_act, 0.0)
    log_tr = jnp.where(valid[:, 0], log_out, 0.0)                               # [T]
    zero = jnp.zeros((1,), dtype)
    e_act = jnp.concatenate([jnp.broadcast_to(zero, (1, n_act)), jnp.cumsum(log_act, 0)], 0)
    e_tr = jnp.concatenate([zero, jnp.cumsum(log_tr)])
    seg = jnp.arange(k)
    is_act = seg % 2 == 0
    act_idx = jnp.minimum(seg // 2, n_act - 1)
    e = jnp.where(is_act[:, None], e_act.T[act_idx], e_tr[None, :])             # [K, T+1]
    alpha = 2.0 * ((k + 1) // 2)
    zeros = jnp.zeros((k,), dtype)
    return _dp.SegmentScores(e, zeros, zeros, jnp.full((k,), alpha - 1.0, dtype), prefix), \
        log_main, w_main


def _update_locations(fix, t_eff, cuts, locs, item_of_action, log_main, w_main, cfg):
    t = fix.shape[0]
    seg = jnp.searchsorted(cuts, jnp.arange(t), side="right") - 1                # [T]
    is_act = (seg % 2 == 0) & (jnp.arange(t) < t_eff)
    action = jnp.clip(seg // 2, 0, item_of_action.shape[0] - 1)
    item = item_of_action[action]                                              # [T]
    g = locs.shape[0]
    lm = jnp.take_along_axis(log_main, item[:, None], axis=1)[:, 0]
    # responsibility of the main component (glance/outlier parts approximated as uniform)
    other = jnp.log(cfg.glance_weight + cfg.outlier_weight) - jnp.log(cfg.table_area)
    r = jax.nn.sigmoid(jnp.log(w_main) + lm - other)
    w = jnp.where(is_act, r, 0.0)[:, None] * jax.nn.one_hot(item, g, dtype=fix.dtype)  # [T, G]
    tot = jnp.sum(w, axis=0)
    new = (w.T @ fix) / jnp.maximum(tot, 1e-12)[:, None]
    return jnp.where(tot[:, None] > 1e-6, new, locs)


def density_peaks(fixations, num_peaks: int = 24, *, bin_size: float = 0.01,
                  smooth: float = 0.015, min_distance: float = 0.04) -> np.ndarray:
    """`[num_peaks, 2]` modes of the fixation density (histogram, Gaussian blur, non-maximum
    suppression), strongest first; padded with far-away points when there are fewer modes.

    Items of interest are where people dwell, so these are plan-free candidate locations.
    Lengths in the fixations' unit (metres by default). The histogram spans the fixations,
    or, where that exceeds 2048 bins a side, their 2-98% quantile box (far outliers are
    dropped); a box that still exceeds it is refused with a `ValueError` (other units?).
    """
    fn = "density_peaks"
    f = _checks.array(fn, "fixations", fixations, shape="[T, 2]", last=2)
    num_peaks = _checks.integer(fn, "num_peaks", num_peaks, lo=1)
    bin_size = _checks.real(fn, "bin_size", bin_size, positive=True)
    smooth = _checks.real(fn, "smooth", smooth, positive=True)
    min_distance = _checks.real(fn, "min_distance", min_distance, lo=0.0, hi=np.inf)
    lo, hi = f.min(0) - 3 * smooth, f.max(0) + 3 * smooth
    if np.any((hi - lo) / bin_size > _MAX_BINS):
        q = np.quantile(f, [0.02, 0.98], axis=0, method="nearest")
        lo, hi = q[0] - 3 * smooth, q[1] + 3 * smooth
        f = f[np.all((f >= lo) & (f <= hi), axis=1)]
        if np.any((hi - lo) / bin_size > _MAX_BINS):
            raise ValueError(
                f"{fn}: the fixations span {np.max(hi - lo):.3g} (2-98% quantiles), over "
                f"{_MAX_BINS} bins of {bin_size:g}; the mixture model's lengths are metres "
                "(`MixtureConfig`): give fixations in metres.")
    import cv2

    n = np.ceil((hi - lo) / bin_size).astype(int) + 1
    ij = np.floor((f - lo) / bin_size).astype(int)
    hist = np.zeros((n[1], n[0]), np.float32)
    np.add.at(hist, (ij[:, 1], ij[:, 0]), 1.0)
    s = smooth / bin_size
    dens = cv2.GaussianBlur(hist, (0, 0), s)
    r = max(int(round(min_distance / bin_size)), 1)
    dil = cv2.dilate(dens, np.ones((2 * r + 1, 2 * r + 1), np.uint8))
    ys, xs = np.nonzero((dens >= dil) & (dens > 0))
    order = np.argsort(-dens[ys, xs], kind="stable")
    cand = (np.stack([xs[order], ys[order]], 1) + 0.5) * bin_size + lo
    keep: list[np.ndarray] = []
    for c in cand:  # greedy non-maximum suppression (plateaus give several maxima)
        if all(np.linalg.norm(c - q) >= min_distance for q in keep):
            keep.append(c)
        if len(keep) == num_peaks:
            break
    pts = np.asarray(keep).reshape(-1, 2)
    out = np.full((num_peaks, 2), 1e3)
    m = min(num_peaks, pts.shape[0])
    out[:m] = pts[:m]
    return out


def _free_scores(fix, t_eff, peaks, k, cfg: MixtureConfig, prefix):
    """Action segments explained by the best of `[P, 2]` candidate peaks (untied)."""
    dtype = fix.dtype
    d2 = jnp.sum((fix[:, None, :] - peaks[None, :, :]) ** 2, axis=-1)            # [T, P]
    s2, sg2 = cfg.sigma ** 2, cfg.glance_sigma ** 2
    log_main = -jnp.log(2 * jnp.pi * s2) - d2 / (2 * s2)
    lg = jax.nn.logsumexp(-jnp.log(2 * jnp.pi * sg2) - d2 / (2 * sg2), axis=-1) - jnp.log(
        peaks.shape[0])
    log_out = -jnp.log(cfg.table_area)
    w_main = 1.0 - cfg.glance_weight - cfg.outlier_weight
    comps = jnp.stack([jnp.log(w_main) + log_main,
                       jnp.broadcast_to(jnp.log(cfg.glance_weight) + lg[:, None], log_main.shape),
                       jnp.full(log_main.shape, jnp.log(cfg.outlier_weight) + log_out)])
    log_act = jax.nn.logsumexp(comps, axis=0)                                   # [T, P]
    valid = (jnp.arange(fix.shape[0]) < t_eff)
    log_act = jnp.where(valid[:, None], log_act, 0.0)
    e_p = jnp.concatenate([jnp.zeros((1, peaks.shape[0]), dtype), jnp.cumsum(log_act, 0)], 0)
    e_tr = jnp.concatenate([jnp.zeros((1,), dtype),
                            jnp.cumsum(jnp.where(valid, log_out, 0.0))])
    return e_p, e_tr


def _free_viterbi(e_p, e_tr, k, prefix, t_eff):
    """Viterbi over cuts where each action takes its best peak: the action table is the running
    max over peaks of `E_p[b] - E_p[a]` (one `[T+1, T+1]` table in memory at a time)."""
    n1 = prefix.shape[0]
    dtype = prefix.dtype
    idx = jnp.arange(n1)
    length = idx[None, :] - idx[:, None]
    ok = length > 0
    alpha = 2.0 * ((k + 1) // 2)
    prior = (alpha - 1.0) * jnp.log(jnp.maximum(length, 1).astype(dtype))

    def act_table():
        def body(acc, e):
            return jnp.maximum(acc, e[None, :] - e[:, None]), None
        init = jnp.full((n1, n1), _dp._NEG, dtype)
        best, _ = jax.lax.scan(body, init, e_p.T)
        return jnp.where(ok, best + prior, _dp._NEG)

    tab_a = act_table()
    tab_t = jnp.where(ok, e_tr[None, :] - e_tr[:, None] + prior, _dp._NEG)
    init = jnp.full((n1,), _dp._NEG, dtype).at[0].set(0.0)

    def fwd(delta, j):
        m = delta[:, None] + jnp.where(j % 2 == 0, tab_a, tab_t)
        return jnp.max(m, axis=0), jnp.argmax(m, axis=0).astype(jnp.int32)

    _, ptrs = jax.lax.scan(fwd, init, jnp.arange(k))

    def back(b, ptr):
        a = ptr[b]
        return a, a

    last = jnp.asarray(t_eff, jnp.int32)
    _, prev = jax.lax.scan(back, last, ptrs, reverse=True)
    return jnp.concatenate([prev, last[None]])


def _segment_peak_locations(fix, t_eff, cuts, e_p, peaks, item_of_action, num_items):
    """Tied item locations from a free segmentation: each action's best peak, then per item
    the median of its actions' peaks."""
    n_act = item_of_action.shape[0]
    a, b = cuts[0:-1:2][:n_act], cuts[1::2][:n_act]
    gain = e_p[b] - e_p[a]                                                     # [L, P]
    best = peaks[jnp.argmax(gain, axis=1)]                                     # [L, 2]
    mask = item_of_action[None, :] == jnp.arange(num_items)[:, None]           # [G, L]
    vals = jnp.where(mask[..., None], best[None], jnp.nan)
    med = jnp.nanmedian(vals, axis=1)
    return jnp.where(jnp.isnan(med), 0.0, med)


@functools.partial(jax.jit, static_argnames=("cfg", "num_items"))
def _mixture_run(fix, t_eff, prefix, item_of_action, peaks, *, cfg: MixtureConfig,
                 num_items: int):
    k = 2 * item_of_action.shape[0] - 1
    e_p, e_tr = _free_scores(fix, t_eff, peaks, k, cfg, prefix)
    free_cuts = _free_viterbi(e_p, e_tr, k, prefix, t_eff)
    locs = _segment_peak_locations(fix, t_eff, free_cuts, e_p, peaks, item_of_action, num_items)

    def body(_, carry):
        locs, _cuts = carry
        scores, log_main, w_main = _mixture_scores(fix, t_eff, locs, item_of_action, k, cfg,
                                                   prefix)
        cuts, _ = _dp.chain_viterbi(scores, t_eff)
        locs = _update_locations(fix, t_eff, cuts, locs, item_of_action, log_main, w_main, cfg)
        return locs, cuts

    locs, cuts = jax.lax.fori_loop(0, cfg.iterations, body, (locs, free_cuts))
    scores, _, _ = _mixture_scores(fix, t_eff, locs, item_of_action, k, cfg, prefix)
    cuts, _ = _dp.chain_viterbi(scores, t_eff)
    fb = _dp.chain_forward_backward(scores, t_eff)
    prior_log_z = _dp.chain_log_z(_dp.SegmentScores(
        jnp.zeros_like(scores.emission_prefix), scores.pair_const, scores.pair_slope,
        scores.prior_power, prefix), t_eff)
    return cuts, fb, fb.log_z - prior_log_z, locs


def segment_mixture(problem: Problem, config: MixtureConfig | None = None) -> Segmentation:
    """The mixture model on a prepared problem (`infer_segments(method="mixture")`)."""
    cfg = MixtureConfig() if config is None else config
    if not isinstance(cfg, MixtureConfig):
        raise TypeError(f"infer_segments: `mixture` must be a glide.MixtureConfig, got "
                        f"{type(cfg).__name__}.")
    t = problem.num_fixations
    try:
        peaks = density_peaks(np.asarray(problem.fixations[:t]), cfg.num_peaks)
    except ValueError as e:
        raise ValueError(f"infer_segments (method='mixture'): {e}") from None
    peaks = jnp.asarray(peaks, jnp.float32)
    # One location per action: the building area is not one point on the table plane (each
    # tower level has its own parallax, thesis 3.5.1), so actions are not tied and, as for
    # the thesis model, the likelihood depends on the plan only through its length L.
    by_len = {n: _mixture_run(problem.fixations, problem.t_eff, problem.prefix,
                              jnp.arange(n, dtype=jnp.int32), peaks, cfg=cfg, num_items=n)
              for n in sorted(set(problem.num_actions))}
    chosen, post, log_ev = _infer_dp.choose(problem, by_len)
    cuts, fb, _, locs = by_len[problem.num_actions[chosen]]
    return Segmentation(jnp.int32(chosen), post, cuts, fb.mean_cuts, jnp.float32(jnp.inf),
                        log_ev, MixtureFit(fb.log_marginals[:, :t + 1], locs), problem.plans,
                        "mixture")
