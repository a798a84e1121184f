"""Known answers for the importance-sampling summaries of GLIDE's `"is"` and `"is-dp"`
(issue 27): hand-computed weights in, plan posterior, per-plan evidence and cuts out."""

from types import SimpleNamespace

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxabs.glide import _infer_alg1
from jaxabs.glide._segmentation import Problem

# float32 sums of a few O(1) terms: a few ulp
F32 = dict(rtol=1e-6, atol=1e-6)

_PICK = ("pick", "a", "l1"), ("place", "a", "l2")
PLANS = (_PICK, (*_PICK, ("pick", "b", "l3")), (("pick", "b", "l3"), ("place", "b", "l1")))


def _problem(t=20):
    return Problem(fixations=None, prefix=None, plan_logits=jnp.zeros((3,)), lambda_m=None,
                   lambda_s=None, d_max=None, num_fixations=t, plans=PLANS)


def test_is_summary_by_hand():
    """Four samples of plans (0, 0, 1, 0) with unnormalised weights (1, 3, 4, 2), plan 2 never
    drawn; plans 0 and 2 have L = 2 (3 cuts + end), plan 1 L = 3 (padded cuts [S, 6])."""
    w = np.array([1.0, 3.0, 4.0, 2.0])
    cuts = np.array([[0, 4, 9, 20, 20, 20], [0, 6, 11, 20, 20, 20],
                     [0, 2, 5, 9, 14, 20], [0, 5, 13, 20, 20, 20]], np.int32)

    @jax.jit   # one compile instead of one per eager op
    def summary(plans, cuts, log_w, log_wn, ess):
        res = SimpleNamespace(samples={"plan": plans, "cuts": cuts}, log_weights=log_w,
                              log_normalized_weights=log_wn, ess=ess)
        return _infer_alg1._summary(res, jnp.zeros((3,)), jnp.array([2, 3, 2], jnp.int32))
    out = summary(jnp.array([0, 0, 1, 0], jnp.int32), jnp.asarray(cuts),
                  jnp.log(jnp.asarray(w, jnp.float32)),
                  jnp.log(jnp.asarray(w / 10, jnp.float32)), jnp.float32(100 / 30))
    plans, sc, logw_n, ess, plan_probs, log_ev, chosen, mean_cuts = out
    # P(plan | F): the normalised weights summed per plan
    np.testing.assert_allclose(plan_probs, [0.6, 0.4, 0.0], **F32)
    # log p(F | plan) = log mean weight of that plan's samples: (1 + 3 + 2) / 3 and 4 / 1
    np.testing.assert_allclose(log_ev[:2], np.log([2.0, 4.0]), **F32)
    assert log_ev[2] == -np.inf
    assert int(chosen) == 0
    # the mean cuts average the samples of the chosen plan's length only (weights 1, 3, 2)
    want = (1 * cuts[0] + 3 * cuts[1] + 2 * cuts[3]) / 6
    np.testing.assert_allclose(mean_cuts, want, **F32)


@pytest.mark.parametrize("chosen,want_cuts", [(0, [0, 3, 8, 20]), (1, [0, 3, 8, 12, 16, 20])])
def test_to_segmentation_rounds_the_chosen_plans_cuts_and_ends_them_at_t(chosen, want_cuts):
    mean = jnp.array([0.0, 3.4, 7.6, 12.49, 15.51, 19.2])    # padded to L = 3's 6 cuts
    pp = jnp.array([0.3, 0.6, 0.3])
    out = (None, None, None, jnp.float32(2.0), pp, jnp.zeros((3,)), jnp.int32(chosen), mean)
    seg = _infer_alg1.to_segmentation(_problem(), out, "is")
    k1 = len(want_cuts)
    assert seg.cuts.tolist() == want_cuts              # rounded; the last is T, not 19
    np.testing.assert_array_equal(seg.mean_cuts, mean[:k1])
    np.testing.assert_allclose(seg.plan_probs, [0.25, 0.5, 0.25], **F32)  # renormalised
    assert int(seg.plan_index) == chosen and seg.method == "is" and seg.plans == PLANS
