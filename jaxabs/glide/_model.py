"""The fixation-program model (thesis 3.4.2-3.4.3, eq. 12-15) as a NumPyro program.

Letters: T fixations, L actions, K = 2L - 1 segments (action, transition, action, ...), P plans,
S importance samples. A segmentation is a vector of K + 1 integer cut points
`0 = c_0 <= c_1 <= ... <= c_K = T`; segment j holds fixations `[c_j, c_{j+1})`, action k is
segment 2k and the transition after it segment 2k + 1 (the thesis's `s_k = c_{2k} + 1`,
`l_k = c_{2k+1}` in 1-based indexing).

The likelihood (eq. 13-15) only involves consecutive pairs inside one segment, so it is computed
from the prefix sums `Q` of the T - 1 consecutive distances in O(K) per segmentation:
a segment `[a, b)` has `n = max(b - a - 1, 0)` pairs with total distance `Q[b-1] - Q[a]`.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import numpyro
import numpyro.distributions as dist

__all__ = ["gamma_mt", "FastDirichlet", "pair_prefix", "segment_loglik", "segmentation_loglik",
           "cuts_from_proportions", "fixation_model", "segment_kinds"]


def pair_prefix(fixations):
    """`[T + 1]` prefix sums of consecutive distances: `Q[i] = sum_{j < i} ||F_{j+1} - F_j||`
    for `i <= T - 1`, and `Q[T] = Q[T - 1]` (so any cut in `0..T` indexes it). Distances are
    computed without overflow or underflow for any finite float32 coordinates."""
    f = jnp.asarray(fixations)
    diff = f[1:] - f[:-1]
    # scaled by a power of two near the largest step (exact), so squares neither overflow
    # nor underflow at extreme magnitudes; bit-identical to the plain norm otherwise
    _, e = jnp.frexp(jnp.max(jnp.abs(diff), initial=0.0))
    s = jnp.ldexp(jnp.ones((), diff.dtype), e)
    d = jnp.linalg.norm(diff / s, axis=-1) * s
    q = jnp.concatenate([jnp.zeros((1,), f.dtype), jnp.cumsum(d)])
    return jnp.concatenate([q, q[-1:]])


def segment_kinds(k: int):
    """`[K]` 1 for action segments (even index), 0 for transitions."""
    return (jnp.arange(k) % 2 == 0).astype(jnp.int32)


def segment_loglik(a, b, is_action, prefix, lambda_m, lambda_s, d_max):
    """Log-likelihood of the pairs inside segments `[a, b)` (eq. 14 or 15); broadcasts.

    Action pairs score `log λm - λm d`; transition pairs `log λs - λs (D_max - d)`.
    """
    n = jnp.maximum(b - a - 1, 0).astype(prefix.dtype)
    s = prefix[jnp.maximum(b - 1, a)] - prefix[a]
    act = n * jnp.log(lambda_m) - lambda_m * s
    trans = n * jnp.log(lambda_s) - lambda_s * (n * d_max - s)
    return jnp.where(is_action, act, trans)


def segmentation_loglik(cuts, prefix, lambda_m, lambda_s, d_max):
    """eq. 13 for `[..., K + 1]` cut points: O(K) gathers from the prefix sums."""
    k = cuts.shape[-1] - 1
    kinds = segment_kinds(k).astype(bool)
    ll = segment_loglik(cuts[..., :-1], cuts[..., 1:], kinds, prefix, lambda_m, lambda_s, d_max)
    return jnp.sum(ll, axis=-1)


def cuts_from_proportions(w, num_fixations):
    """`[..., K]` segment proportions -> `[..., K + 1]` int32 cut points `round(T cumsum(w))`
    with `c_0 = 0` and `c_K = T` (thesis Alg. 1 line 11)."""
    c = jnp.round(num_fixations * jnp.cumsum(w, axis=-1)).astype(jnp.int32)
    c = jnp.clip(c, 0, num_fixations)
    c = c.at[..., -1].set(num_fixations)
    zero = jnp.zeros(c.shape[:-1] + (1,), jnp.int32)
    return jnp.concatenate([zero, c], axis=-1)


_TRIES = 4


def gamma_mt(key, alpha, shape=()):
    """Gamma(alpha, 1) draws by Marsaglia-Tsang with `_TRIES` vectorised proposals.

    JAX's `random.gamma` runs a rejection `while_loop` that is slow when vmapped over 10^5
    samples on CPU. Here all proposals are drawn at once and the first accepted one is kept;
    acceptance is >= 95% per proposal for alpha >= 1, so no proposal is accepted with
    probability < 1e-5 (alpha = 1) to ~1e-9 (alpha = 20, the thesis's 2L), in which case the
    last proposal is used. alpha < 1 uses the boost `Gamma(alpha + 1) U^(1 / alpha)`.
    """
    alpha = jnp.asarray(alpha)
    shape = tuple(shape) or alpha.shape
    a = jnp.broadcast_to(alpha, shape)
    boost = a < 1.0
    a1 = jnp.where(boost, a + 1.0, a)
    d = a1 - 1.0 / 3.0
    c = 1.0 / jnp.sqrt(9.0 * d)
    k_n, k_u, k_b = jax.random.split(key, 3)
    x = jax.random.normal(k_n, (_TRIES, *shape), a.dtype)
    u = jax.random.uniform(k_u, (_TRIES, *shape), a.dtype, minval=1e-38)
    v = (1.0 + c[None] * x) ** 3
    vpos = jnp.maximum(v, 1e-30)
    ok = (v > 0) & (jnp.log(u) < 0.5 * x ** 2 + d[None] - d[None] * vpos
                    + d[None] * jnp.log(vpos))
    first = jnp.argmax(ok, axis=0)
    first = jnp.where(jnp.any(ok, axis=0), first, _TRIES - 1)
    g = d * jnp.take_along_axis(vpos, first[None], axis=0)[0]
    ub = jax.random.uniform(k_b, shape, a.dtype, minval=1e-38)
    return jnp.where(boost, g * ub ** (1.0 / jnp.where(boost, a, 1.0)), g)


class FastDirichlet(dist.Dirichlet):
    """`numpyro.distributions.Dirichlet` (same density) sampled with `gamma_mt`."""

    def sample(self, key, sample_shape=()):
        shape = sample_shape + self.batch_shape + self.event_shape
        g = gamma_mt(key, jnp.broadcast_to(self.concentration, shape))
        g = jnp.maximum(g, jnp.finfo(g.dtype).tiny)
        return g / jnp.sum(g, axis=-1, keepdims=True)


def fixation_model(prefix, plan_logits, plan_num_actions, lambda_m, lambda_s, d_max,
                   num_fixations=None):
    """NumPyro model of a fixation program (Fig. 14, Alg. 1 steps 1-3).

    plan ~ Categorical(plan_logits); its L actions give K = 2L - 1 segments whose proportions
    are symmetric Dirichlet(α = 2L) (padded to the longest plan: a Dirichlet over the padded
    components restricted and renormalised to the first K is exactly Dirichlet(α 1_K)); the cut
    points are `T` times the cumulative proportions; eq. 13-15 enter as a `numpyro.factor`.

    Args:
      prefix: `[T + 1]` from `pair_prefix`.
      plan_logits: `[P]` plan log-prior.
      plan_num_actions: `[P]` int32 number of actions L of each plan.
      lambda_m, lambda_s, d_max: rates (1 / length unit) and maximum distance.
      num_fixations: the real T when `prefix` is padded (may be traced); default
        `prefix.shape[0] - 1`.
    """
    num_fix = prefix.shape[0] - 1 if num_fixations is None else num_fixations
    k_max = 2 * _static_max(plan_num_actions) - 1
    plan = numpyro.sample("plan", dist.Categorical(logits=plan_logits))
    n_act = jnp.asarray(plan_num_actions)[plan]
    k = 2 * n_act - 1
    mask = jnp.arange(k_max) < k
    alpha = (2 * n_act).astype(prefix.dtype)
    conc = jnp.where(mask, alpha, 1.0)
    w = numpyro.sample("proportions", FastDirichlet(conc))
    w = jnp.where(mask, w, 0.0)
    w = w / jnp.sum(w)
    cuts = numpyro.deterministic("cuts", cuts_from_proportions(w, num_fix))
    numpyro.factor("fixations", segmentation_loglik(cuts, prefix, lambda_m, lambda_s, d_max))


def _static_max(plan_num_actions) -> int:
    try:
        return int(np.max(np.asarray(plan_num_actions)))
    except (jax.errors.ConcretizationTypeError, jax.errors.TracerArrayConversionError) as e:
        raise ValueError("fixation_model: `plan_num_actions` must be concrete (close over it)."
                         ) from e
