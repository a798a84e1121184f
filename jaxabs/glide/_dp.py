"""Exact inference over segmentations by semi-Markov dynamic programming (beyond the thesis).

The symmetric Dirichlet prior of the thesis (eq. 12, α = 2L) on the segment proportions,
restricted to integer lengths `l_j >= 1`, is proportional to `prod_j l_j^(α - 1)`, and every
likelihood used in GLIDE is a sum over segments of a score that depends only on the segment's
kind, its item and its end points. So the posterior over the K + 1 cut points is a chain and
forward-backward is exact in O(K T^2) time and O(T^2) memory (one `[T+1, T+1]` score table
at a time, rebuilt inside `lax.scan` from O(T) vectors). The passes are jitted (eager calls
with the same shapes reuse one compiled program).

Letters: T fixations, K segments, S samples. A segment score is

    score_j(a, b) = E_j[b] - E_j[a] + n(a, b) c_j + g_j (Q[b-1] - Q[a]) + (α_j - 1) log(b - a)

for `b > a` (else excluded), with `n(a, b) = b - a - 1` consecutive pairs, `Q` the pair-distance
prefix sums (`pair_prefix`) and `E_j` per-fixation log-emission prefix sums.
"""

from __future__ import annotations

import functools
from typing import NamedTuple

import jax
import jax.numpy as jnp

from jaxabs import _validate as V

__all__ = ["SegmentScores", "ChainResult", "chain_log_z", "chain_forward_backward", "chain_viterbi",
           "chain_sample", "chain_score", "length_prior", "thesis_scores"]

_NEG = -1e30


class SegmentScores(NamedTuple):
    """Parameters of the K segment scores (see module docstring)."""

    emission_prefix: jax.Array  # [K, T+1] float
    pair_const: jax.Array       # [K] float, c_j
    pair_slope: jax.Array       # [K] float, g_j
    prior_power: jax.Array      # [K] float, α_j - 1
    prefix: jax.Array           # [T+1] float, Q
    cell_prior: jax.Array | None = None  # [K] float 0/1: length prior `log g(l)` (see below)


class ChainResult(NamedTuple):
    """Forward-backward output."""

    log_z: jax.Array            # [] log normaliser (sum over segmentations)
    log_marginals: jax.Array    # [K+1, T+1] log P(c_j = t)
    mean_cuts: jax.Array        # [K+1] posterior mean of each cut point


def thesis_scores(prefix, num_segments: int, lambda_m, lambda_s, d_max, *,
                  with_likelihood: bool = True, cell_prior: bool = False) -> SegmentScores:
    """Scores of the thesis model (eq. 13-15 and the Dirichlet(2L) prior) for K segments.

    `cell_prior` uses the cell-averaged length prior `log g(l)` (`length_prior`) instead of
    `(α - 1) log l`: closer to the law of the rounded continuous cuts (used as IS proposal).
    """
    k = V.check_int("thesis_scores", "num_segments", num_segments, min=1)
    dtype = prefix.dtype
    act = (jnp.arange(k) % 2 == 0)
    lm = jnp.asarray(lambda_m, dtype)
    ls = jnp.asarray(lambda_s, dtype)
    dm = jnp.asarray(d_max, dtype)
    c = jnp.where(act, jnp.log(lm), jnp.log(ls) - ls * dm)
    g = jnp.where(act, -lm, ls)
    if not with_likelihood:
        c, g = jnp.zeros_like(c), jnp.zeros_like(g)
    alpha = 2.0 * ((k + 1) // 2)
    power = jnp.full((k,), alpha - 1.0, dtype)
    return SegmentScores(jnp.zeros((k, prefix.shape[0]), dtype), c.astype(dtype),
                         g.astype(dtype), power, prefix,
                         jnp.full((k,), 1.0 if cell_prior else 0.0, dtype))


class _Base(NamedTuple):
    """Segment-independent `[T+1, T+1]` tables, built once per call (rows a, columns b)."""

    ok: jax.Array      # b > a
    pairs: jax.Array   # max(b - a - 1, 0)
    qs: jax.Array      # Q[b-1] - Q[a]
    logl: jax.Array    # log(b - a)


def _base(scores: SegmentScores) -> _Base:
    n1 = scores.prefix.shape[0]
    idx = jnp.arange(n1)
    a, b = idx[:, None], idx[None, :]
    q = scores.prefix
    length = b - a
    return _Base(length > 0, jnp.maximum(length - 1, 0).astype(q.dtype),
                 q[jnp.maximum(b - 1, a)] - q[a],
                 jnp.log(jnp.maximum(length, 1).astype(q.dtype)))


def length_prior(logl, p, cell):
    """Length prior of a segment: `p log l` or, where `cell > 0`, `log g(l)` with
    `g(l) = E[(l + U' - U)^p]` for independent `U, U' ~ U(-1/2, 1/2)`: the continuous
    Dirichlet density averaged over the rounding cells of the segment's two ends (thesis
    model, whose cuts are rounded proportions). Closed form: the second difference
    `g(l) = ((l+1)^(p+2) - 2 l^(p+2) + (l-1)^(p+2)) / ((p+1)(p+2))`, evaluated stably."""
    plain = p * logl
    inv = jnp.exp(-logl)
    s = jnp.expm1((p + 2) * jnp.log1p(inv)) + jnp.expm1((p + 2) * jnp.log1p(-inv))
    cellv = (p + 2) * logl + jnp.log(jnp.maximum(s, 1e-30)) - jnp.log((p + 1) * (p + 2))
    return jnp.where(cell > 0, cellv, plain)


def _table(base: _Base, e, c, g, p, cell):
    """`[T+1, T+1]` table of score_j(a, b) (rows a, columns b)."""
    val = (e[None, :] - e[:, None]) + base.pairs * c + g * base.qs
    val = val + length_prior(base.logl, p, cell)
    return jnp.where(base.ok, val, _NEG)


def _cell(scores: SegmentScores):
    if scores.cell_prior is None:
        return jnp.zeros_like(scores.prior_power)
    return jnp.asarray(scores.cell_prior, scores.prior_power.dtype)


def _xs(scores: SegmentScores):
    return (scores.emission_prefix, scores.pair_const, scores.pair_slope, scores.prior_power,
            _cell(scores))


def _start(scores: SegmentScores):
    """`(base tables, T+1, dtype, initial forward vector [T+1])` shared by every pass."""
    n1 = scores.prefix.shape[0]
    dtype = scores.prefix.dtype
    return _base(scores), n1, dtype, jnp.full((n1,), _NEG, dtype).at[0].set(0.0)


def _last(n1, num_valid):
    return jnp.int32(n1 - 1) if num_valid is None else jnp.asarray(num_valid, jnp.int32)


@jax.jit
def chain_log_z(scores: SegmentScores, num_valid=None):
    """Forward pass only: the log normaliser (e.g. of the prior, for the evidence)."""
    base, n1, dtype, init = _start(scores)

    def fwd(alpha, x):
        nxt = jax.nn.logsumexp(alpha[:, None] + _table(base, *x), axis=0)
        return jnp.maximum(nxt, _NEG), None

    alpha, _ = jax.lax.scan(fwd, init, _xs(scores))
    return alpha[_last(n1, num_valid)]


@jax.jit
def chain_forward_backward(scores: SegmentScores, num_valid=None) -> ChainResult:
    """Exact log normaliser and cut-point marginals of the segmentation chain.

    `num_valid` (traced int, default T) is the real number of fixations when the inputs are
    padded to a bucket length; the last cut is pinned there.
    """
    base, n1, dtype, init = _start(scores)
    last = _last(n1, num_valid)

    def fwd(alpha, x):
        m = _table(base, *x)
        nxt = jax.nn.logsumexp(alpha[:, None] + m, axis=0)
        nxt = jnp.maximum(nxt, _NEG)
        return nxt, nxt

    _, alphas = jax.lax.scan(fwd, init, _xs(scores))
    alphas = jnp.concatenate([init[None], alphas], axis=0)          # [K+1, T+1]
    log_z = alphas[-1, last]
    end = jnp.full((n1,), _NEG, dtype).at[last].set(0.0)

    def bwd(beta, x):
        m = _table(base, *x)
        prv = jax.nn.logsumexp(m + beta[None, :], axis=1)
        prv = jnp.maximum(prv, _NEG)
        return prv, prv

    _, betas = jax.lax.scan(bwd, end, _xs(scores), reverse=True)
    betas = jnp.concatenate([betas, end[None]], axis=0)             # [K+1, T+1]
    log_marg = alphas + betas - log_z
    probs = jnp.exp(log_marg)
    mean = jnp.sum(probs * jnp.arange(n1, dtype=dtype)[None, :], axis=1)
    return ChainResult(log_z, log_marg, mean)


@jax.jit
def chain_viterbi(scores: SegmentScores, num_valid=None):
    """MAP cut points `[K+1]` int32 and their joint score."""
    base, n1, dtype, init = _start(scores)
    last = _last(n1, num_valid)

    def fwd(delta, x):
        m = delta[:, None] + _table(base, *x)
        return jnp.max(m, axis=0), jnp.argmax(m, axis=0).astype(jnp.int32)

    delta, ptrs = jax.lax.scan(fwd, init, _xs(scores))             # ptrs [K, T+1]

    def back(b, ptr):
        a = ptr[b]
        return a, a

    _, prev = jax.lax.scan(back, last, ptrs, reverse=True)
    cuts = jnp.concatenate([prev, last[None]])
    return cuts, delta[last]


_CDF_BUDGET = 2 ** 25  # entries of the `[K, T+1, T+1]` CDF tables `chain_sample` may precompute


@functools.partial(jax.jit, static_argnames=("num_samples",))
def chain_sample(key, scores: SegmentScores, num_samples: int, num_valid=None):
    """`[S, K+1]` exact posterior samples of the cut points (forward filtering, backward
    sampling).

    When the K backward tables fit `_CDF_BUDGET` entries (T up to about 1300 with K = 19),
    each step's conditional `P(c_j = a | c_{j+1} = b)` is precomputed as a CDF over a for
    every b, and a draw is one uniform and a binary search (O(K log T) per sample, the fast
    path when vmapped over many keys). Otherwise each backward step rebuilds one column of
    the score table per sample (O(K T) per sample, O(S T) memory).
    """
    V.check_int("chain_sample", "num_samples", num_samples, min=1)
    base, n1, dtype, init = _start(scores)

    def fwd(alpha, x):
        nxt = jnp.maximum(jax.nn.logsumexp(alpha[:, None] + _table(base, *x), axis=0), _NEG)
        return nxt, alpha

    _, alphas_prev = jax.lax.scan(fwd, init, _xs(scores))          # [K, T+1]: alpha_j
    k_seg = alphas_prev.shape[0]
    keys = jax.random.split(key, k_seg)
    q = scores.prefix
    a = jnp.arange(n1)
    last = jnp.full((num_samples,), _last(n1, num_valid), jnp.int32)

    if k_seg * n1 * n1 <= _CDF_BUDGET:
        def cdf_table(inp):
            alpha, *x = inp
            m = alpha[:, None] + _table(base, *x)                   # [a, b]
            p = jnp.exp(m - jnp.max(m, axis=0, keepdims=True))
            return jnp.cumsum(p, axis=0).T                          # [b, a], unnormalised

        cdfs = jax.lax.map(cdf_table, (alphas_prev, *_xs(scores)))  # [K, T+1, T+1]

        def back_cdf(b, inp):
            k, cdf = inp
            rows = cdf[b]                                            # [S, T+1]
            u = 1.0 - jax.random.uniform(k, b.shape, dtype)          # (0, 1]
            v = u * rows[:, -1]
            nxt = jax.vmap(lambda r, x: jnp.searchsorted(r, x, side="left"))(rows, v)
            nxt = jnp.minimum(nxt, jnp.maximum(b - 1, 0)).astype(jnp.int32)
            return nxt, nxt

        _, prev = jax.lax.scan(back_cdf, last, (keys, cdfs), reverse=True)
        return jnp.concatenate([prev.T, last[:, None]], axis=1)

    def back(b, inp):
        k, alpha, e, c, g, p, cell = inp
        length = b[:, None] - a[None, :]                            # [S, T+1]
        pairs = jnp.maximum(length - 1, 0).astype(dtype)
        qs = q[jnp.maximum(b[:, None] - 1, a[None, :])] - q[a][None, :]
        val = (e[b][:, None] - e[None, :]) + pairs * c + g * qs
        val = val + length_prior(jnp.log(jnp.maximum(length, 1).astype(dtype)), p, cell)
        logits = jnp.where(length > 0, alpha[None, :] + val, _NEG)
        nxt = jax.random.categorical(k, logits, axis=-1).astype(jnp.int32)
        return nxt, nxt

    _, prev = jax.lax.scan(back, last, (keys, alphas_prev, *_xs(scores)), reverse=True)
    return jnp.concatenate([prev.T, last[:, None]], axis=1)


@jax.jit
def chain_score(scores: SegmentScores, cuts):
    """Joint score `sum_j score_j(c_j, c_{j+1})` of `[..., K+1]` cut points (O(K); `-1e30`
    where a segment is empty). `chain_score - chain_log_z` is the chain's log-probability."""
    cuts = jnp.asarray(cuts, jnp.int32)
    a, b = cuts[..., :-1], cuts[..., 1:]                               # [..., K]
    q = scores.prefix
    dtype = q.dtype
    e = scores.emission_prefix                                         # [K, T+1]
    lead = (1,) * (cuts.ndim - 1)
    j = jnp.broadcast_to(jnp.arange(e.shape[0]).reshape(lead + (-1,)), a.shape)
    per = lambda v: jnp.reshape(v, lead + (-1,))                       # noqa: E731  [..., K]
    length = b - a
    val = (e[j, b] - e[j, a]) + jnp.maximum(length - 1, 0).astype(dtype) * per(scores.pair_const)
    val = val + per(scores.pair_slope) * (q[jnp.maximum(b - 1, a)] - q[a])
    val = val + length_prior(jnp.log(jnp.maximum(length, 1).astype(dtype)),
                             per(scores.prior_power), per(_cell(scores)))
    return jnp.sum(jnp.where(length > 0, val, _NEG), axis=-1)
