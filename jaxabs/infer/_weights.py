"""Statistics of importance weights: normalisation, ESS, log-evidence, expectations, quantiles.

Letters: N importance samples, K quantile levels, M resampled draws.

All functions are pure, jittable and vmappable (vmap over independent runs).

References:
  Thesis Appendix A.3 (Anglican's `:importance` query: each sample carries a
  log-weight accumulated from every `observe`); Owen, *Monte Carlo theory,
  methods and examples* (2013), ch. 9, for the self-normalised estimator, its
  delta-method variance and the effective sample size 1 / sum_i p_i^2.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax.scipy.special import logsumexp

from jaxabs import _validate as _v

__all__ = [
    "WeightStats",
    "weight_stats",
    "weighted_mean",
    "weighted_quantile",
    "resample_indices",
]


class WeightStats(NamedTuple):
    """Summary of a set of log-weights."""

    log_normalized_weights: jax.Array  # [N] log p_i, logsumexp == 0
    ess: jax.Array  # [] effective sample size 1 / sum_i p_i^2, in [1, N] (0: all w_i = 0)
    log_evidence: jax.Array  # [] log Z_hat = logsumexp(log w) - log N
    log_evidence_stderr: jax.Array  # [] Monte Carlo standard error of log Z_hat (delta method)


def _check_log_weights(log_weights: jax.Array, name: str = "log_weights",
                       where: str = "weight_stats") -> jax.Array:
    """`[N]` real floating log-weights, N >= 1; concrete ones must not be NaN or +inf.

    `-inf` (a zero weight) is allowed. NaN and `+inf` make every statistic NaN, so
    concrete arrays holding them are refused; traced ones cannot be inspected (see
    `Importance(nonfinite=...)`, which counts and optionally masks them under jit).
    """
    if isinstance(log_weights, (str, bytes)) or log_weights is None:
        _v.fail(where, name, "a float array [N]", log_weights, exc=TypeError)
    log_weights = jnp.asarray(log_weights) if not isinstance(
        log_weights, jax.Array) else log_weights
    if jnp.issubdtype(log_weights.dtype, jnp.complexfloating):
        _v.fail(where, name, "real floating point (complex is never truncated)",
                exc=TypeError, got=f"dtype {log_weights.dtype}")
    if log_weights.ndim != 1:
        raise ValueError(f"{where}: `{name}` must have shape [N]; got shape "
                         f"{log_weights.shape}.")
    if log_weights.shape[0] < 1:
        raise ValueError(f"{where}: `{name}` must hold at least one weight.")
    if not jnp.issubdtype(log_weights.dtype, jnp.floating):
        raise TypeError(f"{where}: `{name}` must be floating point; got {log_weights.dtype}.")
    if not isinstance(log_weights, jax.core.Tracer):
        a = np.asarray(log_weights)
        bad = np.isnan(a) | (a == np.inf)
        if bad.any():
            raise ValueError(
                f"{where}: `{name}` must not hold NaN or +inf (they make every weight, the ESS "
                f"and the evidence NaN), got {int(bad.sum())} of {a.size} (first at index "
                f"{int(np.flatnonzero(bad)[0])}); -inf (a zero weight) is allowed.")
    return log_weights


def weight_stats(log_weights: jax.Array) -> WeightStats:
    """Normalises unnormalised log-weights and estimates the evidence.

    With w_i = p(x, z_i) / q(z_i) and z_i ~ q, Z_hat = (1/N) sum_i w_i is an
    unbiased estimate of the evidence p(x). Its relative variance is estimated
    by the sample variance of w_i / Z_hat = N p_i, so (delta method)
    `se(log Z_hat) = sqrt((N sum_i p_i^2 - 1) / (N - 1)) = sqrt((N / ESS - 1) / (N - 1))`.

    Args:
      log_weights: `[N]` unnormalised log-weights (may contain `-inf`; if all are `-inf`
        the result has ESS 0, log-evidence `-inf`, zero weights and an infinite stderr).
        NaN and `+inf` are refused with a `ValueError` (when concrete).

    Returns:
      `WeightStats(log_normalized_weights [N], ess [], log_evidence [],
      log_evidence_stderr [])`. With N == 1 the standard error is 0.
    """
    return _weight_stats(_check_log_weights(log_weights))


def _weight_stats(log_weights: jax.Array) -> WeightStats:
    """`weight_stats` without the argument checks (for callers that checked or count them)."""
    n = log_weights.shape[0]
    log_total = logsumexp(log_weights)
    # Every weight zero (all -inf, e.g. an impossible observation): report it as ESS 0,
    # log Z = -inf and zero weights instead of the NaNs of -inf - (-inf).
    none = log_total == -jnp.inf
    log_p = jnp.where(none, -jnp.inf, log_weights - jnp.where(none, 0.0, log_total))
    log_sum_p2 = logsumexp(2.0 * log_p)
    ess = jnp.where(none, 0.0, jnp.exp(-log_sum_p2))
    rel_var = jnp.maximum(n * jnp.exp(log_sum_p2) - 1.0, 0.0) / max(n - 1, 1)
    return WeightStats(
        log_normalized_weights=log_p,
        ess=ess,
        log_evidence=log_total - jnp.log(jnp.asarray(n, log_weights.dtype)),
        log_evidence_stderr=jnp.where(none, jnp.inf, jnp.sqrt(rel_var)),
    )


def weighted_mean(values: Any, log_normalized_weights: jax.Array, *,
                  with_stderr: bool = False) -> Any:
    """Self-normalised importance estimate of a posterior mean, leaf by leaf.

    `mu_hat = sum_i p_i f_i`; with `with_stderr`, also the delta-method standard
    error `sqrt(sum_i p_i^2 (f_i - mu_hat)^2)` (Owen 2013, eq. 9.8).

    Args:
      values: pytree of `[N, ...]` arrays f_i (booleans and integers are cast to float).
      log_normalized_weights: `[N]` log p_i (e.g. `result.log_normalized_weights`).
      with_stderr: also return the standard errors.

    Returns:
      A pytree of `[...]` estimates, or `(estimates, stderrs)` with `with_stderr`.
    """
    log_p = _check_log_weights(log_normalized_weights, "log_normalized_weights",
                               "weighted_mean")
    with_stderr = _v.check_bool("weighted_mean", "with_stderr", with_stderr)
    p = jnp.exp(log_p)

    def _mean(v):
        v = jnp.asarray(v)
        if jnp.issubdtype(v.dtype, jnp.complexfloating):
            _v.fail("weighted_mean", "values", "real arrays (complex is never truncated)",
                    exc=TypeError, got=f"dtype {v.dtype}")
        _v.check_shapes("weighted_mean", values=(v, (p.shape[0], ...)))  # [N, ...], jit-safe
        v = v.astype(jnp.result_type(float)) if not jnp.issubdtype(v.dtype, jnp.inexact) else v
        return jnp.tensordot(p, v, axes=1)

    means = jax.tree_util.tree_map(_mean, values)
    if not with_stderr:
        return means

    def _se(v, mu):
        v = jnp.asarray(v).astype(mu.dtype)
        d2 = jnp.square(v - mu[None])
        return jnp.sqrt(jnp.tensordot(jnp.square(p), d2, axes=1))

    return means, jax.tree_util.tree_map(_se, values, means)


def weighted_quantile(values: jax.Array, log_normalized_weights: jax.Array,
                      q: jax.Array) -> jax.Array:
    """Weighted quantiles by inverting the weighted empirical CDF.

    `Q(q) = min { x_(i) : sum_{j <= i} p_(j) >= q }` over the values sorted
    along axis 0 (the "inverted_cdf" definition; with equal weights it matches
    `numpy.quantile(..., method="inverted_cdf")`).

    Args:
      values: `[N, ...]` samples (each trailing element gets its own quantiles).
      log_normalized_weights: `[N]` log p_i.
      q: `[]` or `[K]` levels in [0, 1].

    Returns:
      `[...]` (scalar q) or `[K, ...]` quantiles, dtype of `values`.
    """
    w = "weighted_quantile"
    log_p = _check_log_weights(log_normalized_weights, "log_normalized_weights", w)
    values = _v.check_array(w, "values", values, kind="any", finite=False)
    values = jnp.asarray(values)
    _v.check_shapes(w, values=(values, (log_p.shape[0], ...)))  # chex: [N, ...], jit-safe
    if isinstance(q, (bool, np.bool_)):
        _v.fail(w, "q", "a level in [0, 1] or an array of them, not a bool", q, exc=TypeError)
    q = _v.check_array(w, "q", q, kind="number", ndim=(0, 1))
    if not isinstance(q, jax.core.Tracer) and np.any((np.asarray(q) < 0) | (np.asarray(q) > 1)):
        _v.fail(w, "q", "levels in [0, 1]", got=f"{np.asarray(q).tolist()}"[:80])
    q = jnp.asarray(q, jnp.result_type(float))
    n = values.shape[0]
    flat = values.reshape(n, -1)  # [N, E]
    p = jnp.exp(log_p)

    def _one(col):  # [N] -> [K] or []
        order = jnp.argsort(col)
        cdf = jnp.cumsum(p[order])
        cdf = cdf / cdf[-1]
        idx = jnp.clip(jnp.searchsorted(cdf, q, side="left"), 0, n - 1)
        return col[order][idx]

    out = jax.vmap(_one, in_axes=1, out_axes=-1)(flat)  # [K, E] or [E]
    return out.reshape(q.shape + values.shape[1:])


def resample_indices(key: jax.Array, log_normalized_weights: jax.Array, num_draws: int, *,
                     method: str = "systematic") -> jax.Array:
    """Draws indices of samples with probabilities p_i.

    Args:
      key: PRNG key.
      log_normalized_weights: `[N]` log p_i (unnormalised log-weights work too).
      num_draws: M, how many indices to draw (static).
      method: `"systematic"` (one uniform, stratified; each index appears
        floor(M p_i) or ceil(M p_i) times) or `"multinomial"` (i.i.d. draws).

    Returns:
      `[M]` int32 indices into the N samples.
    """
    w = "resample_indices"
    key = _v.check_key(w, "key", key)
    log_p = _check_log_weights(log_normalized_weights, "log_normalized_weights", w)
    num_draws = _v.check_int(w, "num_draws", num_draws, min=1)
    if not isinstance(method, str):
        _v.fail(w, "method", "'systematic' or 'multinomial'", method, exc=TypeError)
    if method == "multinomial":
        return jax.random.categorical(key, log_p, shape=(num_draws,)).astype(jnp.int32)
    if method != "systematic":
        raise ValueError(f"resample_indices: `method` must be 'systematic' or 'multinomial'; "
                         f"got {method!r}.")
    p = jnp.exp(log_p - logsumexp(log_p))
    cdf = jnp.cumsum(p)
    cdf = cdf / cdf[-1]
    u = (jax.random.uniform(key, dtype=cdf.dtype) + jnp.arange(num_draws, dtype=cdf.dtype))
    u = u / num_draws
    idx = jnp.searchsorted(cdf, u, side="right")
    return jnp.clip(idx, 0, log_p.shape[0] - 1).astype(jnp.int32)
