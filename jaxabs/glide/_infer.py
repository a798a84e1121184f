"""Segmenting a fixation program against plans (thesis Alg. 1 steps 1-3): the dispatcher.

Four methods share one result type, `Segmentation` (its method-specific parts in `extras`),
each in its own file:

* `"is"` — the thesis's importance sampling with the prior as proposal, Alg. 1
  (`_infer_alg1.py`). It collapses on real-sized problems (ESS ~ 1).
* `"is-dp"` — the same model and engine with the exact DP posterior as proposal
  (`_infer_is_dp.py`), ESS ~ 0.9 S.
* `"dp"` — the exact posterior of the thesis model's integer restriction by semi-Markov
  forward-backward (`_infer_dp.py`).
* `"mixture"` — a better-specified model inferred by DP inside a hard EM over item locations
  (`_infer_mixture.py`), the default: it is the only model whose posterior puts the boundaries
  where they are (glide quick suite: 100% of cubes within 10 cm against 57-60% for the thesis
  model's exact posterior; `"is"` reaches 97% only because its ESS-1 estimate is the single
  best prior draw, which the Dirichlet(2L) prior keeps near equal segment lengths).

Letters: T fixations, P plans, L actions, K = 2L - 1 segments, S samples.
Padding: T is padded up to a multiple of `bucket` (default 256) so demonstrations of different
lengths share one compiled program; a compile happens per (bucket, S, plan lengths) only.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from jaxabs.glide import _checks
from jaxabs.glide._infer_alg1 import segment_alg1
from jaxabs.glide._infer_dp import segment_dp
from jaxabs.glide._infer_is_dp import segment_is_dp
from jaxabs.glide._infer_mixture import MixtureConfig, segment_mixture
from jaxabs.glide._planner import Plan
from jaxabs.glide._segmentation import Segmentation, prepare

__all__ = ["METHODS", "infer_segments"]

METHODS = ("is", "is-dp", "dp", "mixture")


def infer_segments(fixations, plans: Sequence[Plan], *, key, num_samples: int = 10_000,
                   lambda_m: float, lambda_s: float, d_max: float, method: str = "mixture",
                   plan_log_prior: Any = None, mixture: MixtureConfig | None = None,
                   bucket: int = 256) -> Segmentation:
    """Aligns a fixation program with the plans: chosen plan, boundaries, weights, ESS.

    Args:
      fixations: `[T, 2]` fixations on the table plane (metres).
      plans: candidate plans (from `enumerate_plans`).
      key: one PRNG key (used by `"is"`, `"is-dp"`; checked for every method).
      num_samples: importance samples S (`"is"`, `"is-dp"`; per plan length for `"is-dp"`).
      lambda_m, lambda_s: rates of the action / transition exponentials (eq. 14-15), 1/metre.
      d_max: maximum distance between fixations (the table diameter in the thesis).
      method: `"is"` (thesis Alg. 1, prior proposal), `"is-dp"` (the same IS with the exact
        DP posterior as proposal), `"dp"` (exact posterior of the thesis model's integer
        restriction) or `"mixture"` (better-specified model, the default: see the module
        docstring and the `glide` benchmark for why).
      plan_log_prior: `[P]` log p(plan), up to a constant (default uniform; see
        `plan_log_prior`); `-inf` is a plan of probability 0 (posterior 0), all `-inf` is an
        error.
      mixture: `MixtureConfig` for `"mixture"`.
      bucket: pad T to a multiple of this to reuse compiled programs.

    Returns:
      a `Segmentation`; its posteriors are never NaN. Bad arguments raise `TypeError` or
      `ValueError` naming the argument (see `glide.engine.prepare` for the magnitudes
      accepted).

    Example:
      >>> demo = simulate(jax.random.key(0))
      >>> seg = infer_segments(demo.fixations, [demo.plan], key=jax.random.key(1),
      ...                      num_samples=1000, lambda_m=123., lambda_s=15.9, d_max=1.2)

    References: thesis 3.4.3, eq. 10-15, Alg. 1.
    """
    fn = "infer_segments"
    method = _checks.choice(fn, "method", method, METHODS)
    key = _checks.prng_key(fn, "key", key)
    num_samples = _checks.integer(fn, "num_samples", num_samples, lo=1)
    if mixture is not None and not isinstance(mixture, MixtureConfig):
        raise TypeError(f"{fn}: `mixture` must be a glide.MixtureConfig or None, got "
                        f"{type(mixture).__name__}.")
    problem = prepare(fixations, plans, lambda_m=lambda_m, lambda_s=lambda_s, d_max=d_max,
                      plan_log_prior=plan_log_prior, bucket=bucket, fn=fn)
    if method == "is":
        return segment_alg1(key, problem, num_samples=num_samples)
    if method == "is-dp":
        return segment_is_dp(key, problem, num_samples=num_samples)
    if method == "dp":
        return segment_dp(problem)
    return segment_mixture(problem, mixture)
