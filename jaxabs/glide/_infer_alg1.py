"""Thesis Alg. 1 steps 1-3: importance sampling of segmentations with the prior as proposal.

Each of S draws of the NumPyro `fixation_model` samples a plan (step 1), Dirichlet(2L) segment
proportions turned into cut points (step 2) and is weighted by the fixation likelihood eq. 13-15
(step 3, a `numpyro.factor`). All S draws are one jitted, vmapped call of the general engine
`jaxabs.infer.Importance` (`seed`/`trace` handlers); the weights are normalised with
logsumexp, the boundaries are their weighted average (line 24) and the effective sample size is
`1 / sum w^2`. On real-sized problems the weight of one draw dominates (ESS ~ 1): see
`_infer_is_dp.py` for the same model with a far better proposal.

Letters: T fixations, P plans, L actions, K = 2L - 1 segments, S samples.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np

from jaxabs.glide._model import fixation_model
from jaxabs.glide._segmentation import ImportanceSamples, Problem, Segmentation
from jaxabs.infer import Importance

__all__ = ["segment_alg1"]


def _thesis_model(prefix, t_eff, plan_logits, lambda_m, lambda_s, d_max, *,
                  num_actions: tuple[int, ...]):
    # The model's T is the real length; the padded prefix beyond it is never read.
    fixation_model(prefix, plan_logits, np.asarray(num_actions, np.int32), lambda_m, lambda_s,
                   d_max, num_fixations=t_eff)


@functools.lru_cache(maxsize=64)
def engine(num_samples: int, num_actions: tuple[int, ...], guide=None) -> Importance:
    """The general `jaxabs.infer.Importance` engine on the thesis model with `guide` (None:
    the prior), cached per static setting (one compile per bucket length, S, plan lengths)."""
    model = functools.partial(_thesis_model, num_actions=num_actions)
    return Importance(model, guide and functools.partial(guide, num_actions=num_actions),
                      num_samples=num_samples)


def _summary(res, plan_logits, n_act):
    plans, cuts = res.samples["plan"], res.samples["cuts"]
    logw_n = res.log_normalized_weights
    w = jnp.exp(logw_n)
    onehot = jax.nn.one_hot(plans, plan_logits.shape[0], dtype=w.dtype)    # [S, P]
    # IS estimate of log p(F | plan) = log mean of the weights of the samples of that plan
    # (-inf for a plan that no sample drew).
    counts = jnp.sum(onehot, axis=0)
    log_ev = jax.nn.logsumexp(jnp.where(onehot > 0, res.log_weights[:, None], -jnp.inf),
                              axis=0) - jnp.log(jnp.maximum(counts, 1.0))
    plan_probs = w @ onehot
    chosen = jnp.argmax(plan_probs).astype(jnp.int32)
    same_len = n_act[plans] == n_act[chosen]
    wc = jnp.where(same_len, w, 0.0)
    wc = wc / jnp.maximum(jnp.sum(wc), 1e-38)
    mean_cuts = wc @ cuts.astype(w.dtype)
    return plans, cuts, logw_n, res.ess, plan_probs, log_ev, chosen, mean_cuts


@functools.partial(jax.jit, static_argnames=("num_samples", "num_actions"))
def run(key, prefix, t_eff, plan_logits, lambda_m, lambda_s, d_max, *, num_samples: int,
        num_actions: tuple[int, ...]):
    """Alg. 1 lines 3-24: S prior draws in one vmapped call of `Importance.draw`. Returns
    `(sample_plans, sample_cuts, log_weights, ess, plan_probs, log_evidence, chosen,
    mean_cuts)`."""
    res = engine(num_samples, num_actions).draw(key, prefix, t_eff, plan_logits, lambda_m,
                                                lambda_s, d_max)
    return _summary(res, plan_logits, jnp.asarray(num_actions, jnp.int32))


def to_segmentation(problem: Problem, out, method: str) -> Segmentation:
    """A `Segmentation` from the outputs of `run` (or of `_infer_is_dp.run`)."""
    sp, sc, lw, ess, pp, lev, chosen, mean_cuts = out
    k1 = 2 * problem.num_actions[int(chosen)]
    mean_k = mean_cuts[:k1]
    cuts = jnp.round(mean_k).astype(jnp.int32).at[-1].set(problem.num_fixations)
    pp = pp / jnp.sum(pp)  # the weights sum to 1 up to rounding
    return Segmentation(chosen, pp, cuts, mean_k, ess, lev, ImportanceSamples(lw, sc, sp),
                        problem.plans, method)


def segment_alg1(key, problem: Problem, *, num_samples: int) -> Segmentation:
    """Thesis Alg. 1 steps 1-3 on a prepared problem (`infer_segments(method="is")`)."""
    out = run(key, problem.prefix, problem.t_eff, problem.plan_logits, problem.lambda_m,
              problem.lambda_s, problem.d_max, num_samples=num_samples,
              num_actions=problem.num_actions)
    return to_segmentation(problem, out, "is")
