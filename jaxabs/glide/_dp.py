"""Exact inference over segmentations by semi-Markov dynamic programming (beyond the thesis).

The symmetric Dirichlet prior of the thesis (eq. 12, α = 2L) on the segment proportions,
restricted to integer lengths `l_j >= 1`, is proportional to `prod_j l_j^(α - 1)`, and every
likelihood used in GLIDE is a sum over segments of a score that depends only on the segment's
kind, its item and its end points. So the posterior over the K + 1 cut points is a chain and
forward-backward is exact in O(K T^2) time and O(T^2) memory (one `[T+1, T+1]` score table
at a time, rebuilt inside `lax.scan` from O(T) vectors).

Letters: T fixations, K segments, S samples. A segment score is

    score_j(a, b) = E_j[b] - E_j[a] + n(a, b) c_j + g_j (Q[b-1] - Q[a]) + (α_j - 1) log(b - a)

for `b > a` (else excluded), with `n(a, b) = b - a - 1` consecutive pairs, `Q` the pair-distance
prefix sums (`pair_prefix`) and `E_j` per-fixation log-emission prefix sums.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

__all__ = ["SegmentScores", "ChainResult", "chain_log_z", "chain_forward_backward", "chain_viterbi",
           "chain_sample", "thesis_scores"]

_NEG = -1e30


class SegmentScores(NamedTuple):
    """Parameters of the K segment scores (see module docstring)."""

    emission_prefix: jax.Array  # [K, T+1] float
    pair_const: jax.Array       # [K] float, c_j
    pair_slope: jax.Array       # [K] float, g_j
    prior_power: jax.Array      # [K] float, α_j - 1
    prefix: jax.Array           # [T+1] float, Q


class ChainResult(NamedTuple):
    """Forward-backward output."""

    log_z: jax.Array            # [] log normaliser (sum over segmentations)
    log_marginals: jax.Array    # [K+1, T+1] log P(c_j = t)
    mean_cuts: jax.Array        # [K+1] posterior mean of each cut point


def thesis_scores(prefix, num_segments: int, lambda_m, lambda_s, d_max, *,
                  with_likelihood: bool = True) -> SegmentScores:
    """Scores of the thesis model (eq. 13-15 and the Dirichlet(2L) prior) for K segments."""
    k = num_segments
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
                         g.astype(dtype), power, prefix)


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


def _table(base: _Base, e, c, g, p):
    """`[T+1, T+1]` table of score_j(a, b) (rows a, columns b)."""
    val = (e[None, :] - e[:, None]) + base.pairs * c + g * base.qs + p * base.logl
    return jnp.where(base.ok, val, _NEG)


def _xs(scores: SegmentScores):
    return (scores.emission_prefix, scores.pair_const, scores.pair_slope, scores.prior_power)


def _start(scores: SegmentScores):
    """`(base tables, T+1, dtype, initial forward vector [T+1])` shared by every pass."""
    n1 = scores.prefix.shape[0]
    dtype = scores.prefix.dtype
    return _base(scores), n1, dtype, jnp.full((n1,), _NEG, dtype).at[0].set(0.0)


def _last(n1, num_valid):
    return jnp.int32(n1 - 1) if num_valid is None else jnp.asarray(num_valid, jnp.int32)


def chain_log_z(scores: SegmentScores, num_valid=None):
    """Forward pass only: the log normaliser (e.g. of the prior, for the evidence)."""
    base, n1, dtype, init = _start(scores)

    def fwd(alpha, x):
        nxt = jax.nn.logsumexp(alpha[:, None] + _table(base, *x), axis=0)
        return jnp.maximum(nxt, _NEG), None

    alpha, _ = jax.lax.scan(fwd, init, _xs(scores))
    return alpha[_last(n1, num_valid)]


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


def chain_sample(key, scores: SegmentScores, num_samples: int, num_valid=None):
    """`[S, K+1]` exact posterior samples of the cut points (forward filtering, backward
    sampling); each backward step needs only one column of the score table per sample."""
    base, n1, dtype, init = _start(scores)

    def fwd(alpha, x):
        nxt = jnp.maximum(jax.nn.logsumexp(alpha[:, None] + _table(base, *x), axis=0), _NEG)
        return nxt, alpha

    _, alphas_prev = jax.lax.scan(fwd, init, _xs(scores))          # [K, T+1]: alpha_j
    keys = jax.random.split(key, alphas_prev.shape[0])
    q = scores.prefix
    a = jnp.arange(n1)

    def back(b, inp):
        k, alpha, e, c, g, p = inp
        length = b[:, None] - a[None, :]                            # [S, T+1]
        pairs = jnp.maximum(length - 1, 0).astype(dtype)
        qs = q[jnp.maximum(b[:, None] - 1, a[None, :])] - q[a][None, :]
        val = (e[b][:, None] - e[None, :]) + pairs * c + g * qs
        val = val + p * jnp.log(jnp.maximum(length, 1).astype(dtype))
        logits = jnp.where(length > 0, alpha[None, :] + val, _NEG)
        nxt = jax.random.categorical(k, logits, axis=-1).astype(jnp.int32)
        return nxt, nxt

    last = jnp.full((num_samples,), _last(n1, num_valid), jnp.int32)
    _, prev = jax.lax.scan(back, last, (keys, alphas_prev, *_xs(scores)), reverse=True)
    return jnp.concatenate([prev.T, last[:, None]], axis=1)
