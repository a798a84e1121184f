"""Importance sampling of the thesis model with the exact DP posterior as proposal (not in the
thesis).

The same model and engine as thesis Alg. 1 (`_infer_alg1.py`), with `DPCellProposal` as the
guide: cut points from the exact semi-Markov posterior (`_dp.py`, cell-averaged length prior),
offsets inside their rounding cells from a grid chain. It targets the thesis's own
(continuous-Dirichlet) posterior with an ESS of ~0.9 S (glide quick suite: median 9136 of 10^4
samples, against 1.0 of 10^5 for the prior proposal).

Letters: T fixations, P plans, L actions, K = 2L - 1 segments, S samples, G grid bins.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np
import numpyro
import numpyro.distributions as dist

from jaxabs.glide import _dp, _infer_alg1
from jaxabs.glide._model import cuts_from_proportions
from jaxabs.glide._segmentation import Problem, Segmentation

__all__ = ["DPCellProposal", "segment_is_dp"]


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


@functools.partial(jax.jit, static_argnames=("num_samples", "num_actions", "k1_max"))
def _group(key, prefix, t_eff, plan_logits, lambda_m, lambda_s, d_max, *, num_samples: int,
           num_actions: tuple[int, ...], k1_max: int):
    """One `Importance` run over plans of one length (compiled per length, S and bucket).
    Returns `(log p(F | L), local sample plans, cuts padded to k1_max, log-weights, ESS,
    weighted mean cuts padded to k1_max)`."""
    res = _infer_alg1.engine(num_samples, num_actions, _dp_guide).draw(
        key, prefix, t_eff, plan_logits, lambda_m, lambda_s, d_max)
    cuts = res.samples["cuts"]
    pad = ((0, 0), (0, k1_max - cuts.shape[1]))
    w = jnp.exp(res.log_normalized_weights)
    w = w / jnp.maximum(jnp.sum(w), 1e-38)  # float32 exps of 1e4 weights sum to 1 +- 4e-5
    mean = jnp.pad(w @ cuts.astype(w.dtype), pad[1], mode="edge")
    return (res.log_evidence, res.samples["plan"], jnp.pad(cuts, pad, mode="edge"),
            res.log_normalized_weights, res.ess, mean)


def run(key, prefix, t_eff, plan_logits, lambda_m, lambda_s, d_max, *, num_samples: int,
        num_actions: tuple[int, ...]):
    """IS of the thesis model with the exact DP posterior as proposal, per plan length.

    Plans are grouped by length L; each group is one `Importance` run whose evidence estimate
    `p(F | group)` combines the groups: `P(plan | F) ∝ P(plan) p(F | group(plan))`. A group
    whose plans all have prior probability 0 gets posterior 0 (its run, on a uniform prior,
    only gives the evidence). The samples and weights returned are those of the chosen plan's
    group. Returns the outputs of `_infer_alg1.run`.
    """
    n_act = np.asarray(num_actions, np.int32)
    lengths = sorted(set(num_actions))
    keys = jax.random.split(key, len(lengths))
    log_prior = jax.nn.log_softmax(plan_logits)
    num_p = plan_logits.shape[0]
    plan_probs = jnp.zeros((num_p,), log_prior.dtype)
    log_ev = jnp.zeros((num_p,), log_prior.dtype)
    runs, log_group = [], []
    for i, length in enumerate(lengths):
        idx = np.nonzero(n_act == length)[0]
        possible = jnp.any(jnp.isfinite(log_prior[idx]))
        out = _group(keys[i], prefix, t_eff, jnp.where(possible, plan_logits[idx], 0.0),
                     lambda_m, lambda_s, d_max, num_samples=num_samples,
                     num_actions=tuple(int(n) for n in n_act[idx]), k1_max=2 * max(lengths))
        runs.append((idx, possible, out))
        log_ev = log_ev.at[idx].set(out[0])
        log_group.append(jnp.where(possible, jax.nn.logsumexp(log_prior[idx]) + out[0],
                                   -jnp.inf))
    group_post = jax.nn.softmax(jnp.stack(log_group))
    for g, (idx, possible, _) in enumerate(runs):
        within = jax.nn.softmax(jnp.where(possible, log_prior[idx], 0.0))
        plan_probs = plan_probs.at[idx].set(jnp.where(possible, group_post[g] * within, 0.0))
    chosen = jnp.argmax(plan_probs).astype(jnp.int32)
    idx, _, (_, plans, cuts, logw_n, ess, mean_cuts) = runs[
        lengths.index(int(n_act[int(chosen)]))]
    return (jnp.asarray(idx, jnp.int32)[plans], cuts, logw_n, ess, plan_probs, log_ev, chosen,
            mean_cuts)


def segment_is_dp(key, problem: Problem, *, num_samples: int) -> Segmentation:
    """IS with the DP posterior as proposal on a prepared problem (`method="is-dp"`)."""
    out = run(key, problem.prefix, problem.t_eff, problem.plan_logits, problem.lambda_m,
              problem.lambda_s, problem.d_max, num_samples=num_samples,
              num_actions=problem.num_actions)
    return _infer_alg1.to_segmentation(problem, out, "is-dp")
