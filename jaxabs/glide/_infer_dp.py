"""The exact posterior of the thesis model by semi-Markov forward-backward (beyond the thesis).

The thesis model's integer restriction (`_dp.py`): plan posterior from the exact evidence
`p(F | plan)`, MAP boundaries (Viterbi), posterior mean and per-cut marginals. The thesis
likelihood depends on the plan only through its length L, so one pass serves every plan of
that length.

Letters: T fixations, P plans, L actions, K = 2L - 1 segments.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp

from jaxabs.glide import _dp
from jaxabs.glide._segmentation import CutMarginals, Problem, Segmentation, plan_posterior

__all__ = ["segment_dp"]


@functools.partial(jax.jit, static_argnames=("num_segments",))
def run(prefix, t_eff, lambda_m, lambda_s, d_max, *, num_segments: int):
    """`(MAP cuts [K+1], ChainResult, log p(F | L))` for plans of K = `num_segments`."""
    sc = _dp.thesis_scores(prefix, num_segments, lambda_m, lambda_s, d_max)
    fb = _dp.chain_forward_backward(sc, t_eff)
    prior_log_z = _dp.chain_log_z(
        _dp.thesis_scores(prefix, num_segments, lambda_m, lambda_s, d_max,
                          with_likelihood=False), t_eff)
    cuts, _ = _dp.chain_viterbi(sc, t_eff)
    return cuts, fb, fb.log_z - prior_log_z


def choose(problem: Problem, by_length: dict) -> tuple[int, jax.Array, jax.Array]:
    """`(chosen plan, plan posterior [P], log-evidence [P])` from per-length results whose
    third entry is `log p(F | L)`."""
    log_ev = jnp.stack([by_length[n][2] for n in problem.num_actions])
    post = plan_posterior(problem.plan_logits, log_ev)
    return int(jnp.argmax(post)), post, log_ev


def segment_dp(problem: Problem) -> Segmentation:
    """The exact posterior on a prepared problem (`infer_segments(method="dp")`)."""
    by_len = {n: run(problem.prefix, problem.t_eff, problem.lambda_m, problem.lambda_s,
                     problem.d_max, num_segments=2 * n - 1)
              for n in sorted(set(problem.num_actions))}
    chosen, post, log_ev = choose(problem, by_len)
    cuts, fb, _ = by_len[problem.num_actions[chosen]]
    extras = CutMarginals(fb.log_marginals[:, :problem.num_fixations + 1])
    return Segmentation(jnp.int32(chosen), post, cuts, fb.mean_cuts, jnp.float32(jnp.inf),
                        log_ev, extras, problem.plans, "dp")
