"""Segmenting a fixation program against plans (thesis Alg. 1 steps 1-3) and learning rates.

Four methods share one result type, `Segmentation`:

* `"is"` — the thesis's importance sampling with the prior as proposal (Alg. 1): S draws of
  the NumPyro `fixation_model` in one jitted, vmapped call of the general engine
  `jaxabs.infer.Importance` (`seed`/`trace` handlers), weights from its `numpyro.factor` site
  normalised with logsumexp, the weighted-average boundaries and the effective sample size
  `1 / sum w^2`. It collapses on real-sized problems (ESS ~ 1).
* `"is-dp"` — the same model and engine with `DPCellProposal` as the guide: cut points from
  the exact semi-Markov posterior (`_dp.py`, cell-averaged length prior), offsets inside
  their rounding cells from a grid chain. It targets the thesis's own (continuous-Dirichlet)
  posterior with an ESS of ~0.9 S (glide quick suite: median 9136 of 10^4 samples, against
  1.0 of 10^5 for `"is"`).
* `"dp"` — the exact posterior of the same model by semi-Markov forward-backward (`_dp.py`):
  plan posterior from the exact evidence, MAP boundaries, per-cut marginals.
* `"mixture"` — a better-specified model, inferred by DP inside a hard EM over item locations:
  fixations of an action segment are a mixture of a Gaussian around the item's location (one
  location per physical item, so the 5 `place` steps share the building area), glances to the
  other items and uniform tracker outliers; transition fixations are uniform over the table.
  Initialised plan-free: fixation-density modes are candidate item locations and a first DP
  lets each action take its best candidate.

`"mixture"` is the default: it is the only model whose posterior puts the boundaries where
they are (glide quick suite, 30 cubes, parallax-corrected localisation: mixture 100% of cubes
within 10 cm, median error 1.6 cm, boundary error 0.16 fixations; the thesis model's actual
posterior, by `"is-dp"` or `"dp"`, 57-60% and 26-29 fixations, because its consecutive-
distance likelihood scores wrong segmentations above the true one; `"is"` reaches 97% only
because its ESS-1 estimate is the single best prior draw, which the Dirichlet(2L) prior keeps
near equal segment lengths).

Letters: T fixations, P plans, L actions, K = 2L - 1 segments, S samples, G items.
Padding: T is padded up to a multiple of `bucket` (default 256) so demonstrations of different
lengths share one compiled program; a compile happens per (bucket, S, plan lengths) only.
"""

from __future__ import annotations

import dataclasses
import functools
from collections.abc import Sequence
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
import numpyro
import numpyro.distributions as dist
from flax import struct

from jaxabs.glide import _dp
from jaxabs.glide._model import cuts_from_proportions, fixation_model, pair_prefix
from jaxabs.glide._planner import Plan, location_group
from jaxabs.infer import Importance

__all__ = ["Segmentation", "MixtureConfig", "Rates", "DPCellProposal", "infer_segments",
           "fit_rates", "plan_items", "labels_from_cuts"]


@struct.dataclass
class Segmentation:
    """Result of `infer_segments` (Alg. 1 steps 1-3).

    `cuts[j]` .. `cuts[j+1]` (0-based, end exclusive) is segment j of the chosen plan: action k
    is segment 2k, the transition after it segment 2k + 1.
    """

    plan_index: jax.Array        # [] int32 chosen (posterior-mode) plan
    plan_probs: jax.Array        # [P] posterior over plans
    cuts: jax.Array              # [K+1] int32 boundaries of the chosen plan
    mean_cuts: jax.Array         # [K+1] float posterior (weighted) mean of the cuts
    ess: jax.Array               # [] effective sample size (S for exact posterior samples)
    log_weights: jax.Array       # [S] normalised log-weights ("is"; empty otherwise)
    sample_cuts: jax.Array       # [S, K_max+1] int32 sampled cuts ("is"; empty otherwise)
    sample_plans: jax.Array      # [S] int32 sampled plan indices ("is"; empty otherwise)
    log_marginals: jax.Array     # [K+1, T+1] log P(cut j = t) ("dp", "mixture"; else empty)
    log_evidence: jax.Array      # [P] log p(F | plan) (exact for "dp"; IS estimate for "is")
    locations: jax.Array         # [L, 2] per-action item locations ("mixture"; else empty)
    plans: tuple = struct.field(pytree_node=False, default=())
    method: str = struct.field(pytree_node=False, default="is")
    items: tuple = struct.field(pytree_node=False, default=())

    @classmethod
    def from_cuts(cls, plans: Sequence[Plan], cuts, *, plan_index: int = 0,
                  method: str = "given") -> Segmentation:
        """A segmentation given by `[K+1]` cut points of `plans[plan_index]` (ground truth,
        a labelled demonstration or an external segmenter)."""
        plans = tuple(tuple(tuple(s) for s in p) for p in plans)
        c = jnp.asarray(cuts, jnp.int32)
        n_act = len(plans[plan_index])
        if c.shape != (2 * n_act,):
            raise ValueError(f"Segmentation.from_cuts: `cuts` must be [{2 * n_act}] for a plan "
                             f"of {n_act} actions, got {c.shape}.")
        probs = jax.nn.one_hot(plan_index, len(plans))
        return cls(jnp.int32(plan_index), probs, c, c.astype(jnp.float32), jnp.float32(np.nan),
                   jnp.zeros((0,)), jnp.zeros((0, c.shape[0]), jnp.int32),
                   jnp.zeros((0,), jnp.int32), jnp.zeros((0, 0)), jnp.zeros((len(plans),)),
                   jnp.zeros((0, 2)), plans, method, plan_items(plans)[0])

    @property
    def plan(self) -> Plan:
        """The chosen plan."""
        return self.plans[int(self.plan_index)]

    def action_segments(self) -> list[tuple[tuple[str, str, str], int, int]]:
        """`[(step, start, end)]` of the chosen plan's actions (end exclusive)."""
        c = np.asarray(self.cuts)
        return [(step, int(c[2 * k]), int(c[2 * k + 1])) for k, step in enumerate(self.plan)]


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


class Rates(dict):
    """`fit_rates` result: `lambda_m`, `lambda_s`, `d_max`, `sigma` (a dict)."""


def plan_items(plans: Sequence[Plan]) -> tuple[tuple[str, ...], np.ndarray]:
    """Physical items (location groups) and `[P, L_max]` int32 item index per action (-1 pad)."""
    items: list[str] = []
    for p in plans:
        for step in p:
            g = location_group(step[2])
            if g not in items:
                items.append(g)
    l_max = max(len(p) for p in plans)
    idx = np.full((len(plans), l_max), -1, np.int32)
    for i, p in enumerate(plans):
        for k, step in enumerate(p):
            idx[i, k] = items.index(location_group(step[2]))
    return tuple(items), idx


def labels_from_cuts(cuts, num_fixations: int) -> np.ndarray:
    """`[T]` segment index of each fixation from `[K+1]` cuts."""
    c = np.asarray(cuts)
    return np.searchsorted(c, np.arange(num_fixations), side="right") - 1


def _bucket(t: int, bucket: int) -> int:
    return int(-(-t // bucket) * bucket)


def _pad(fix: jax.Array, n: int) -> jax.Array:
    t = fix.shape[0]
    if n == t:
        return fix
    return jnp.concatenate([fix, jnp.broadcast_to(fix[-1:], (n - t, 2))], axis=0)


# --------------------------------------------------------------------------- IS (thesis)


def _thesis_model(prefix, t_eff, plan_logits, lambda_m, lambda_s, d_max, *,
                  num_actions: tuple[int, ...]):
    # The model's T is the real length; the padded prefix beyond it is never read.
    fixation_model(prefix, plan_logits, np.asarray(num_actions, np.int32), lambda_m, lambda_s,
                   d_max, num_fixations=t_eff)


_GRID = 16  # bins per cut offset in the DP proposal's rounding-cell chain


def _offset_chain(lengths, power, grid: int):
    """Grid chain over the K - 1 inner cut offsets `δ_j ∈ [-1/2, 1/2)` given integer segment
    lengths `[K]`: potentials `φ_j = power log(l_j + δ_{j+1} - δ_j)` at bin centres, `δ_0 =
    δ_K = 0`. Returns `(centres [G], forward messages [K-1, G], log Z)`."""
    dtype = power.dtype
    x = (jnp.arange(grid, dtype=dtype) + 0.5) / grid - 0.5                  # [G]
    lf = lengths.astype(dtype)

    def phi(j, xa, xb):
        return power * jnp.log(jnp.maximum(lf[j] + xb - xa, 1e-6))

    m0 = phi(0, 0.0, x)                                                      # [G]

    def fwd(m, j):
        nxt = jax.nn.logsumexp(m[:, None] + phi(j, x[:, None], x[None, :]), axis=0)
        return nxt, nxt

    k = lengths.shape[0]
    _, ms = jax.lax.scan(fwd, m0, jnp.arange(1, k - 1))
    msgs = jnp.concatenate([m0[None], ms], axis=0)                           # [K-1, G]
    log_z = jax.nn.logsumexp(msgs[-1] + phi(k - 1, x, 0.0))
    return x, msgs, log_z, phi


class DPCellProposal(dist.Distribution):
    """Proposal for the segment proportions of `fixation_model` from the exact DP posterior.

    A draw samples cut points `c` from the semi-Markov posterior of the same likelihood with
    the cell-averaged length prior `log g(l)` (`chain_sample` on `thesis_scores(...,
    cell_prior=True)`), then the offsets `δ_j = T cumsum(w)_j - c_j ∈ [-1/2, 1/2)` of the
    K - 1 inner cuts inside their rounding cells from a 16-bin grid chain with the Dirichlet's
    potentials `(α - 1) log(l_j + δ_{j+1} - δ_j)` (forward filtering, backward sampling;
    uniform inside a bin). So `q(w) = P_DP(c) P_grid(bins | c) (16 T)^(K-1)`, close to the
    thesis posterior, and the ESS stays a large fraction of S. Segmentations with an empty
    segment (allowed by the continuous prior, mass below `(1/T)^α`) are never proposed.

    Args:
      scores: `SegmentScores` of the K segments (`thesis_scores(..., cell_prior=True)`).
      num_fixations: the real T (may be traced).
    """

    support = dist.constraints.simplex
    pytree_data_fields = ("scores", "num_fixations", "log_z")

    def __init__(self, scores: _dp.SegmentScores, num_fixations, *, validate_args=None):
        self.scores = scores
        self.num_fixations = jnp.asarray(num_fixations, jnp.int32)
        self.log_z = _dp.chain_log_z(scores, self.num_fixations)
        k = scores.pair_const.shape[0]
        super().__init__(batch_shape=(), event_shape=(k,), validate_args=validate_args)

    def sample(self, key, sample_shape=()):
        if sample_shape:
            raise ValueError("DPCellProposal.sample: draw one value per key (vmap over keys).")
        k_cut, k_bin, k_in = jax.random.split(key, 3)
        cuts = _dp.chain_sample(k_cut, self.scores, 1, self.num_fixations)[0]     # [K+1]
        dtype = self.scores.prefix.dtype
        t = self.num_fixations.astype(dtype)
        k = cuts.shape[0] - 1
        if k == 1:
            return jnp.ones((1,), dtype)
        x, msgs, _, phi = _offset_chain(jnp.diff(cuts), self.scores.prior_power[0], _GRID)
        keys = jax.random.split(k_bin, k - 1)
        g_last = jax.random.categorical(keys[-1], msgs[-1] + phi(k - 1, x, 0.0))

        def back(g_next, inp):
            j, kk, m = inp
            g = jax.random.categorical(kk, m + phi(j, x, x[g_next]))
            return g, g

        _, gs = jax.lax.scan(back, g_last, (jnp.arange(1, k - 1), keys[:-1], msgs[:-1]),
                             reverse=True)
        bins = jnp.concatenate([gs, g_last[None]])                              # [K-1]
        off = x[bins] + jax.random.uniform(k_in, (k - 1,), dtype, -0.5, 0.5) / _GRID
        inner = cuts[1:-1].astype(dtype) + off
        u = jnp.concatenate([jnp.zeros((1,), dtype), inner, t[None]]) / t
        return jnp.diff(u)

    def log_prob(self, value):
        t_int = self.num_fixations
        cuts = cuts_from_proportions(value, t_int)
        k = value.shape[-1]
        dtype = value.dtype
        t = t_int.astype(dtype)
        lp = _dp.chain_score(self.scores, cuts) - self.log_z
        if k == 1:
            return lp
        off = t * jnp.cumsum(value)[:-1] - cuts[1:-1].astype(dtype)
        bins = jnp.clip(jnp.floor((off + 0.5) * _GRID).astype(jnp.int32), 0, _GRID - 1)
        x, _, log_zg, phi = _offset_chain(jnp.diff(cuts), self.scores.prior_power[0], _GRID)
        xs = jnp.concatenate([jnp.zeros((1,), dtype), x[bins], jnp.zeros((1,), dtype)])
        path = jnp.sum(jax.vmap(phi)(jnp.arange(k), xs[:-1], xs[1:]))
        return lp + path - log_zg + (k - 1) * (jnp.log(t) + jnp.log(float(_GRID)))


def _dp_guide(prefix, t_eff, plan_logits, lambda_m, lambda_s, d_max, *,
              num_actions: tuple[int, ...]):
    # Plans of one length only: the thesis likelihood depends on the plan through L alone, so
    # within such a group the plan posterior is its prior and the guide proposes from it.
    if len(set(num_actions)) != 1:
        raise ValueError("DP-proposal IS runs one plan length at a time.")
    numpyro.sample("plan", dist.Categorical(logits=plan_logits))
    k = 2 * num_actions[0] - 1
    sc = _dp.thesis_scores(prefix, k, lambda_m, lambda_s, d_max, cell_prior=True)
    numpyro.sample("proportions", DPCellProposal(sc, t_eff))


@functools.lru_cache(maxsize=64)
def _engine(num_samples: int, num_actions: tuple[int, ...], proposal: str) -> Importance:
    """The general `jaxabs.infer.Importance` engine on GLIDE's model, cached per static
    setting (so one compile per bucket length, S and plan lengths)."""
    model = functools.partial(_thesis_model, num_actions=num_actions)
    guide = None if proposal == "prior" else functools.partial(_dp_guide,
                                                                num_actions=num_actions)
    return Importance(model, guide, num_samples=num_samples)


def _is_summary(res, num_plans, n_act):
    plans, cuts = res.samples["plan"], res.samples["cuts"]
    logw_n = res.log_normalized_weights
    w = jnp.exp(logw_n)
    onehot = jax.nn.one_hot(plans, num_plans, dtype=w.dtype)        # [S, P]
    plan_probs = w @ onehot
    # IS estimate of log p(F | plan) = log mean of the weights of the samples of that plan.
    counts = jnp.sum(onehot, axis=0)
    log_ev = jax.nn.logsumexp(res.log_weights[:, None] + jnp.log(onehot + 1e-38), axis=0) - \
        jnp.log(jnp.maximum(counts, 1.0))
    chosen = jnp.argmax(plan_probs).astype(jnp.int32)
    same_len = n_act[plans] == n_act[chosen]
    wc = jnp.where(same_len, w, 0.0)
    wc = wc / jnp.maximum(jnp.sum(wc), 1e-38)
    mean_cuts = wc @ cuts.astype(w.dtype)
    return plans, cuts, logw_n, res.ess, plan_probs, log_ev, chosen, mean_cuts


@functools.partial(jax.jit, static_argnames=("num_samples", "num_actions"))
def _is_run(key, prefix, t_eff, plan_logits, lambda_m, lambda_s, d_max, *, num_samples: int,
            num_actions: tuple[int, ...]):
    """Thesis Alg. 1: prior-proposal IS, S samples in one vmapped call of `Importance.draw`."""
    res = _engine(num_samples, num_actions, "prior").draw(
        key, prefix, t_eff, plan_logits, lambda_m, lambda_s, d_max)
    return _is_summary(res, plan_logits.shape[0], jnp.asarray(num_actions, jnp.int32))


@functools.partial(jax.jit, static_argnames=("num_samples", "num_actions"))
def _is_dp_run(key, prefix, t_eff, plan_logits, lambda_m, lambda_s, d_max, *,
               num_samples: int, num_actions: tuple[int, ...]):
    """IS of the thesis model with the exact DP posterior as proposal, per plan length.

    Plans are grouped by length L; each group is one `Importance` run whose evidence estimate
    `p(F | group)` combines the groups: `P(plan | F) ∝ P(plan) p(F | group(plan))`. The
    samples and weights returned are those of the chosen plan's group.
    """
    n_act = np.asarray(num_actions, np.int32)
    lengths = sorted(set(num_actions))
    keys = jax.random.split(key, len(lengths))
    log_prior = jax.nn.log_softmax(plan_logits)
    runs, log_group = [], []
    for i, length in enumerate(lengths):
        idx = np.nonzero(n_act == length)[0]
        sub = tuple(int(n) for n in n_act[idx])
        res = _engine(num_samples, sub, "dp").draw(keys[i], prefix, t_eff, plan_logits[idx],
                                                   lambda_m, lambda_s, d_max)
        runs.append((idx, res))
        log_group.append(jax.nn.logsumexp(log_prior[idx]) + res.log_evidence)
    log_group = jnp.stack(log_group)
    group_post = jax.nn.softmax(log_group)
    plan_probs = jnp.zeros((plan_logits.shape[0],), log_prior.dtype)
    log_ev = jnp.zeros((plan_logits.shape[0],), log_prior.dtype)
    for g, (idx, res) in enumerate(runs):
        within = jax.nn.softmax(log_prior[idx])
        plan_probs = plan_probs.at[idx].set(group_post[g] * within)
        log_ev = log_ev.at[idx].set(res.log_evidence)
    chosen = jnp.argmax(plan_probs).astype(jnp.int32)
    # Return the chosen group's samples (padded to the longest plan's K + 1 cuts).
    g_star = jnp.searchsorted(jnp.asarray(lengths), jnp.asarray(n_act)[chosen])
    k1_max = 2 * max(lengths)

    def pick(g):
        idx, res = runs[g]
        cuts = res.samples["cuts"]
        cuts = jnp.pad(cuts, ((0, 0), (0, k1_max - cuts.shape[1])), mode="edge")
        plans = jnp.asarray(idx, jnp.int32)[res.samples["plan"]]
        w = jnp.exp(res.log_normalized_weights)
        return (plans, cuts, res.log_normalized_weights, res.ess,
                jnp.pad(w @ res.samples["cuts"].astype(w.dtype),
                        (0, k1_max - res.samples["cuts"].shape[1]), mode="edge"))

    outs = [pick(g) for g in range(len(runs))]
    sel = jax.tree_util.tree_map(lambda *xs: jnp.stack(xs)[g_star], *outs)
    plans, cuts, logw_n, ess, mean_cuts = sel
    return plans, cuts, logw_n, ess, plan_probs, log_ev, chosen, mean_cuts


# --------------------------------------------------------------------------- mixture model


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


def _group_medians(fix, t_eff, cuts, item_of_action, num_items):
    t = fix.shape[0]
    seg = jnp.searchsorted(cuts, jnp.arange(t), side="right") - 1
    is_act = (seg % 2 == 0) & (jnp.arange(t) < t_eff)
    item = item_of_action[jnp.clip(seg // 2, 0, item_of_action.shape[0] - 1)]
    mask = is_act[None, :] & (item[None, :] == jnp.arange(num_items)[:, None])  # [G, T]
    vals = jnp.where(mask[..., None], fix[None], jnp.nan)
    med = jnp.nanmedian(vals, axis=1)
    return jnp.where(jnp.isnan(med), jnp.nanmedian(jnp.where(
        (jnp.arange(t) < t_eff)[:, None], fix, jnp.nan), axis=0)[None], med)


def density_peaks(fixations, num_peaks: int = 24, *, bin_size: float = 0.01,
                  smooth: float = 0.015, min_distance: float = 0.04) -> np.ndarray:
    """`[num_peaks, 2]` modes of the fixation density (histogram, Gaussian blur, non-maximum
    suppression), strongest first; padded with far-away points when there are fewer modes.

    Items of interest are where people dwell, so these are plan-free candidate locations.
    """
    import cv2

    f = np.asarray(fixations, np.float64)
    lo = f.min(0) - 3 * smooth
    hi = f.max(0) + 3 * smooth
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


# --------------------------------------------------------------------------- exact DP


@functools.partial(jax.jit, static_argnames=("num_segments",))
def _dp_run(prefix, t_eff, lambda_m, lambda_s, d_max, *, num_segments: int):
    sc = _dp.thesis_scores(prefix, num_segments, lambda_m, lambda_s, d_max)
    fb = _dp.chain_forward_backward(sc, t_eff)
    prior_log_z = _dp.chain_log_z(
        _dp.thesis_scores(prefix, num_segments, lambda_m, lambda_s, d_max,
                          with_likelihood=False), t_eff)
    cuts, _ = _dp.chain_viterbi(sc, t_eff)
    return cuts, fb, fb.log_z - prior_log_z


# --------------------------------------------------------------------------- driver


def _check_inputs(fixations, plans):
    f = jnp.asarray(fixations, jnp.float32)
    if f.ndim != 2 or f.shape[1] != 2:
        raise ValueError(f"infer_segments: `fixations` must be [T, 2], got {f.shape}.")
    if not plans:
        raise ValueError("infer_segments: `plans` must be a non-empty list of plans.")
    for p in plans:
        if not p or any(len(step) != 3 for step in p):
            raise ValueError("infer_segments: each plan must be a non-empty sequence of "
                             "(action, object, location) triples.")
    k_max = 2 * max(len(p) for p in plans) - 1
    if f.shape[0] < k_max + 1:
        raise ValueError(f"infer_segments: need at least {k_max + 1} fixations for plans of "
                         f"{k_max} segments, got {f.shape[0]}.")
    if not bool(jnp.all(jnp.isfinite(f))):
        raise ValueError("infer_segments: `fixations` contains NaN/inf (drop invalid rays).")
    return f


def infer_segments(fixations, plans: Sequence[Plan], *, key, num_samples: int = 10_000,
                   lambda_m: float, lambda_s: float, d_max: float, method: str = "mixture",
                   plan_log_prior: Any = None, mixture: MixtureConfig | None = None,
                   bucket: int = 256) -> Segmentation:
    """Aligns a fixation program with the plans: chosen plan, boundaries, weights, ESS.

    Args:
      fixations: `[T, 2]` fixations on the table plane (metres).
      plans: candidate plans (from `enumerate_plans`).
      key: PRNG key (used by `"is"`, `"is-dp"`).
      num_samples: importance samples S (`"is"`, `"is-dp"`; per plan length for `"is-dp"`).
      lambda_m, lambda_s: rates of the action / transition exponentials (eq. 14-15), 1/metre.
      d_max: maximum distance between fixations (the table diameter in the thesis).
      method: `"is"` (thesis Alg. 1, prior proposal), `"is-dp"` (the same IS with the exact
        DP posterior as proposal), `"dp"` (exact posterior of the thesis model's integer
        restriction) or `"mixture"` (better-specified model, the default: see the module
        docstring and the `glide` benchmark for why).
      plan_log_prior: `[P]` log p(plan) (default uniform; see `plan_log_prior`).
      mixture: `MixtureConfig` for `"mixture"`.
      bucket: pad T to a multiple of this to reuse compiled programs.

    Returns:
      a `Segmentation`.

    Example:
      >>> demo = simulate(jax.random.key(0))
      >>> seg = infer_segments(demo.fixations, [demo.plan], key=jax.random.key(1),
      ...                      num_samples=1000, lambda_m=123., lambda_s=15.9, d_max=1.2)

    References: thesis 3.4.3, eq. 10-15, Alg. 1.
    """
    if method not in ("is", "is-dp", "dp", "mixture"):
        raise ValueError(f"infer_segments: `method` must be 'is', 'is-dp', 'dp' or 'mixture', "
                         f"got {method!r}.")
    for name, v in (("lambda_m", lambda_m), ("lambda_s", lambda_s), ("d_max", d_max)):
        if not (np.ndim(v) == 0 and np.isfinite(v) and v > 0):
            raise ValueError(f"infer_segments: `{name}` must be a positive finite number, got "
                             f"{v!r}.")
    if isinstance(bucket, bool) or not isinstance(bucket, (int, np.integer)) or bucket < 1:
        raise ValueError(f"infer_segments: `bucket` must be an int >= 1, got {bucket!r}.")
    if plan_log_prior is not None and np.shape(plan_log_prior) != (len(plans),):
        raise ValueError(f"infer_segments: `plan_log_prior` must be [P] = [{len(plans)}] (one "
                         f"per plan), got shape {np.shape(plan_log_prior)}.")
    plans = [tuple(tuple(s) for s in p) for p in plans]
    f = _check_inputs(fixations, plans)
    t = int(f.shape[0])
    n_pad = _bucket(t, bucket)
    fp = _pad(f, n_pad)
    prefix = pair_prefix(fp)
    t_eff = jnp.int32(t)
    num_p = len(plans)
    logits = (jnp.zeros((num_p,), jnp.float32) if plan_log_prior is None
              else jnp.asarray(plan_log_prior, jnp.float32).reshape(num_p))
    lm, ls, dm = (jnp.float32(lambda_m), jnp.float32(lambda_s), jnp.float32(d_max))
    n_act = tuple(len(p) for p in plans)
    items, _ = plan_items(plans)
    empty_f = jnp.zeros((0,), jnp.float32)
    empty_i = jnp.zeros((0,), jnp.int32)

    if method in ("is", "is-dp"):
        if num_samples < 1:
            raise ValueError(f"infer_segments: `num_samples` must be >= 1, got {num_samples}.")
        run = _is_run if method == "is" else _is_dp_run
        sp, sc, lw, ess, pp, lev, chosen, mean_cuts = run(
            key, prefix, t_eff, logits, lm, ls, dm, num_samples=int(num_samples),
            num_actions=n_act)
        k1 = 2 * n_act[int(chosen)]
        mean_k = mean_cuts[:k1]
        cuts = jnp.round(mean_k).astype(jnp.int32).at[-1].set(t)
        return Segmentation(chosen, pp, cuts, mean_k, ess, lw, sc, sp, jnp.zeros((0, 0)), lev,
                            jnp.zeros((0, 2)), tuple(plans), method, items)

    if method == "dp":
        # The thesis likelihood depends on the plan only through its length L.
        by_len = {length: _dp_run(prefix, t_eff, lm, ls, dm, num_segments=2 * length - 1)
                  for length in sorted(set(n_act))}
        log_ev = jnp.stack([by_len[n][2] for n in n_act])
        post = jax.nn.softmax(logits + log_ev)
        chosen = int(jnp.argmax(post))
        cuts, fb, _ = by_len[n_act[chosen]]
        return Segmentation(jnp.int32(chosen), post, cuts, fb.mean_cuts, jnp.float32(np.inf),
                            empty_f, jnp.zeros((0, 2 * n_act[chosen]), jnp.int32), empty_i,
                            fb.log_marginals[:, :t + 1], log_ev, jnp.zeros((0, 2)),
                            tuple(plans), method, items)

    cfg = mixture or MixtureConfig()
    peaks = jnp.asarray(density_peaks(np.asarray(f), cfg.num_peaks), jnp.float32)
    # One location per action: the building area is not one point on the table plane (each
    # tower level has its own parallax, thesis 3.5.1), so actions are not tied and, as for
    # the thesis model, the likelihood depends on the plan only through its length L.
    mix_by_len = {
        length: _mixture_run(fp, t_eff, prefix, jnp.arange(length, dtype=jnp.int32), peaks,
                             cfg=cfg, num_items=length)
        for length in sorted(set(n_act))}
    results = [mix_by_len[n] for n in n_act]
    log_ev = jnp.stack([r[2] for r in results])
    post = jax.nn.softmax(logits + log_ev)
    chosen = int(jnp.argmax(post))
    cuts, fb, _, locs = results[chosen]
    return Segmentation(jnp.int32(chosen), post, cuts, fb.mean_cuts, jnp.float32(np.inf),
                        empty_f, jnp.zeros((0, 2 * n_act[chosen]), jnp.int32), empty_i,
                        fb.log_marginals[:, :t + 1], log_ev, locs, tuple(plans), method, items)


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
    if isinstance(fixations, (list, tuple)):
        fl, ll = list(fixations), list(labelled_segments)
    else:
        fl, ll = [fixations], [labelled_segments]
    if len(fl) != len(ll):
        raise ValueError("fit_rates: `fixations` and `labelled_segments` lengths differ.")
    d_act, d_tr, dev = [], [], []
    for f, lab in zip(fl, ll, strict=True):
        f = np.asarray(f, np.float64)
        lab = np.asarray(lab)
        if f.ndim != 2 or f.shape[1] != 2:
            raise ValueError(f"fit_rates: `fixations` must be [T, 2], got {f.shape}.")
        if lab.shape[0] != f.shape[0]:
            lab = labels_from_cuts(lab, f.shape[0])
        d = np.linalg.norm(np.diff(f, axis=0), axis=1)
        same = lab[1:] == lab[:-1]
        d_act.append(d[same & (lab[1:] % 2 == 0)])
        d_tr.append(d[same & (lab[1:] % 2 == 1)])
        for s in np.unique(lab[lab % 2 == 0]):
            pts = f[lab == s]
            dev.append(np.abs(pts - np.median(pts, axis=0)).ravel())
    da, dt = np.concatenate(d_act), np.concatenate(d_tr)
    if da.size == 0 or dt.size == 0:
        raise ValueError("fit_rates: need pairs inside both action and transition segments.")
    dm = float(d_max) if d_max is not None else float(max(da.max(), dt.max()))
    dev_all = np.concatenate(dev)
    sigma = float(1.4826 * np.median(dev_all))
    return Rates(lambda_m=float(1.0 / da.mean()),
                 lambda_s=float(1.0 / max(np.mean(np.maximum(dm - dt, 0.0)), 1e-9)),
                 d_max=dm, mean_step_action=float(da.mean()),
                 mean_step_transition=float(dt.mean()), sigma=sigma)
