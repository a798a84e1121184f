"""The result of segmenting a fixation program (`Segmentation`) and the prepared problem that every
inference method reads (`Problem`, built by `prepare`).

Letters: T fixations, N = T padded to a bucket, P plans, L actions, K = 2L - 1 segments,
S samples. `cuts[j]` .. `cuts[j+1]` (0-based, end exclusive) is segment j of the chosen plan:
action k is segment 2k, the transition after it segment 2k + 1; `cuts[0] = 0`, `cuts[K] = T`.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from jaxabs.glide import _checks
from jaxabs.glide._model import pair_prefix
from jaxabs.glide._planner import Plan, location_group

__all__ = ["Segmentation", "ImportanceSamples", "CutMarginals", "MixtureFit", "Problem",
           "prepare", "plan_items", "labels_from_cuts", "plan_posterior"]

LOGLIK_MAX = 1e20  # largest |rate * distance| summed over the fixations (float32 headroom)
_LENGTH_RANGE = (1e-35, 1e35)  # d_max and the rates (their logs and products stay finite)


@struct.dataclass
class ImportanceSamples:
    """The weighted samples of `"is"` (thesis Alg. 1) and `"is-dp"`."""

    log_weights: jax.Array    # [S] normalised log-weights
    sample_cuts: jax.Array    # [S, K_max+1] int32 sampled cuts (padded to the longest plan)
    sample_plans: jax.Array   # [S] int32 sampled plan indices


@struct.dataclass
class CutMarginals:
    """The exact posterior's per-cut marginals (`"dp"`)."""

    log_marginals: jax.Array  # [K+1, T+1] log P(cut j = t)


@struct.dataclass
class MixtureFit:
    """The mixture model's posterior marginals at its fitted item locations (`"mixture"`)."""

    log_marginals: jax.Array  # [K+1, T+1] log P(cut j = t)
    locations: jax.Array      # [L, 2] per-action item locations


@struct.dataclass
class Segmentation:
    """Result of `infer_segments` (Alg. 1 steps 1-3), or a segmentation given by its cuts.

    The fields are common to every method; what only one method computes is in `extras`
    (`ImportanceSamples` for `"is"`/`"is-dp"`, `CutMarginals` for `"dp"`, `MixtureFit` for
    `"mixture"`, None for a given segmentation).
    """

    plan_index: jax.Array     # [] int32 chosen (posterior-mode) plan
    plan_probs: jax.Array     # [P] posterior over plans (0 where the prior is 0)
    cuts: jax.Array           # [K+1] int32 boundaries of the chosen plan
    mean_cuts: jax.Array      # [K+1] float posterior (weighted) mean of the cuts
    ess: jax.Array            # [] effective sample size (inf: exact posterior or given cuts)
    log_evidence: jax.Array   # [P] log p(F | plan) (IS estimate, -inf for a plan no sample
    #                           drew; exact for "dp"; 0 for a given segmentation)
    extras: Any = None        # method-specific record (see above)
    plans: tuple = struct.field(pytree_node=False, default=())
    method: str = struct.field(pytree_node=False, default="given")

    @classmethod
    def from_cuts(cls, plans: Sequence[Plan], cuts, *, plan_index: int = 0,
                  method: str = "given") -> Segmentation:
        """A segmentation given by `[K+1]` cut points of `plans[plan_index]` (ground truth,
        a labelled demonstration or an external segmenter): non-decreasing, `cuts[0] = 0`."""
        fn = "Segmentation.from_cuts"
        plans = tuple(_checks.plans(fn, plans))
        plan_index = _checks.integer(fn, "plan_index", plan_index, lo=0, hi=len(plans) - 1)
        c = _checks.array(fn, "cuts", cuts, shape="[K+1]", integral=True)
        n_act = len(plans[plan_index])
        if c.shape != (2 * n_act,):
            raise ValueError(f"{fn}: `cuts` must be [{2 * n_act}] for a plan "
                             f"of {n_act} actions, got {c.shape}.")
        if c[0] != 0 or np.any(np.diff(c) < 0) or c[-1] < 1 or c[-1] > np.iinfo(np.int32).max:
            raise ValueError(f"{fn}: `cuts` must be non-decreasing from 0 to T >= 1, got "
                             f"{c.tolist()[:12]}.")
        if not isinstance(method, str):
            raise TypeError(f"{fn}: `method` must be a str, got {type(method).__name__}.")
        c = jnp.asarray(c, jnp.int32)
        probs = jax.nn.one_hot(plan_index, len(plans))
        return cls(jnp.int32(plan_index), probs, c, c.astype(jnp.float32), jnp.float32(np.inf),
                   jnp.zeros((len(plans),)), None, plans, method)

    @property
    def plan(self) -> Plan:
        """The chosen plan."""
        return self.plans[int(self.plan_index)]

    @property
    def items(self) -> tuple[str, ...]:
        """The physical items (location groups) of the plans, in first-use order."""
        return plan_items(self.plans)[0]

    @property
    def num_fixations(self) -> int:
        """T, the number of fixations segmented (the last cut)."""
        return int(self.cuts[-1])

    def action_segments(self) -> list[tuple[tuple[str, str, str], int, int]]:
        """`[(step, start, end)]` of the chosen plan's actions (end exclusive)."""
        c = np.asarray(self.cuts)
        return [(step, int(c[2 * k]), int(c[2 * k + 1])) for k, step in enumerate(self.plan)]


def check_covers(fn: str, segmentation, num_fixations: int, name: str = "fixations") -> None:
    """`segmentation` is a `Segmentation` of exactly `num_fixations` fixations."""
    if not isinstance(segmentation, Segmentation):
        raise TypeError(f"{fn}: `segmentation` must be a glide.Segmentation, got "
                        f"{type(segmentation).__name__}.")
    if segmentation.num_fixations != num_fixations:
        raise ValueError(f"{fn}: `segmentation` covers {segmentation.num_fixations} fixations "
                         f"(its last cut) but `{name}` has {num_fixations}.")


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
    """`[T]` segment index of each fixation from `[K+1]` non-decreasing cuts."""
    fn = "labels_from_cuts"
    c = _checks.array(fn, "cuts", cuts, shape="[K+1]", integral=True)
    t = _checks.integer(fn, "num_fixations", num_fixations, lo=1)
    if np.any(np.diff(c) < 0):
        raise ValueError(f"{fn}: `cuts` must be non-decreasing, got {c.tolist()[:12]}.")
    return np.searchsorted(c, np.arange(t), side="right") - 1


def plan_posterior(plan_logits, log_evidence):
    """`[P]` softmax of prior + evidence; a plan of prior probability 0 (logit -inf) gets 0,
    never NaN, whatever its evidence (`prepare` guarantees one plan of positive prior)."""
    possible = jnp.isfinite(plan_logits)
    z = jnp.where(possible, plan_logits + log_evidence, -jnp.inf)
    # every possible plan with evidence -inf (no sample of it had weight): fall back to the prior
    z = jnp.where(jnp.any(jnp.isfinite(z)), z, jnp.where(possible, plan_logits, -jnp.inf))
    return jax.nn.softmax(z)


@dataclasses.dataclass(frozen=True)
class Problem:
    """Validated, padded inputs of one segmentation problem (built by `prepare`)."""

    fixations: jax.Array      # [N, 2] float32, the last fixation repeated beyond T
    prefix: jax.Array         # [N+1] float32 pair-distance prefix sums (`pair_prefix`)
    plan_logits: jax.Array    # [P] float32 plan log-prior (-inf: impossible plan)
    lambda_m: jax.Array       # [] float32
    lambda_s: jax.Array       # [] float32
    d_max: jax.Array          # [] float32
    num_fixations: int        # T
    plans: tuple              # P plans of (action, object, location) triples

    @property
    def num_actions(self) -> tuple[int, ...]:
        return tuple(len(p) for p in self.plans)

    @property
    def t_eff(self) -> jax.Array:
        """T as a traced-friendly int32 (so padded lengths share one compile)."""
        return jnp.int32(self.num_fixations)


def prepare(fixations, plans: Sequence[Plan], *, lambda_m, lambda_s, d_max,
            plan_log_prior=None, bucket: int = 256, fn: str = "prepare") -> Problem:
    """Checks the inputs of a segmentation and pads them to a multiple of `bucket`.

    Raises `TypeError`/`ValueError` naming `fn` and the argument. Magnitudes are refused where
    float32 would overflow: rates and `d_max` outside `[1e-35, 1e35]`, or a log-likelihood
    scale `max(lambda_m, lambda_s) * max(path length, T d_max)` above 1e20 (fixations, rates
    and `d_max` in different units). Within these, scaling fixations and `d_max` by c and the
    rates by 1/c leaves the cuts of `"dp"` and `"is-dp"` for a plan unchanged (distances are
    computed overflow- and underflow-safely; tested at c = 1e30 and 1e-30).

    Units matter in two places, both properties of the thesis likelihood (eq. 13-15), not of
    the numerics: it is a density in the fixations' unit with one factor per pair of
    consecutive fixations inside a segment, so (1) plans of different lengths score different
    numbers of pairs and the plan posterior across lengths depends on the unit (the thesis
    uses metres), and (2) `"is"` can draw an empty segment, which scores one more pair. The
    mixture model's lengths are metres (`MixtureConfig`).
    """
    plans = _checks.plans(fn, plans)
    f = _checks.array(fn, "fixations", fixations, shape="[T, 2]", last=2, finite=False)
    if not np.all(np.isfinite(f)):
        raise ValueError(f"{fn}: `fixations` contains NaN/inf (drop invalid rays).")
    rates = {}
    for name, v in (("lambda_m", lambda_m), ("lambda_s", lambda_s), ("d_max", d_max)):
        rates[name] = _checks.real(fn, name, v, positive=True)
        lo, hi = _LENGTH_RANGE
        if not lo <= rates[name] <= hi:
            raise ValueError(f"{fn}: `{name}` must be in [{lo:g}, {hi:g}] (float32 range), "
                             f"got {rates[name]!r}.")
    bucket = _checks.integer(fn, "bucket", bucket, lo=1)
    k_max = 2 * max(len(p) for p in plans) - 1
    t = f.shape[0]
    if t < k_max + 1:
        raise ValueError(f"{fn}: need at least {k_max + 1} fixations for plans of "
                         f"{k_max} segments, got {t}.")
    path = float(np.sum(np.hypot(*np.diff(f, axis=0).T)))
    scale = max(rates["lambda_m"], rates["lambda_s"]) * max(path, t * rates["d_max"])
    if not np.isfinite(path) or path > 1e36 or scale > LOGLIK_MAX:
        raise ValueError(
            f"{fn}: the log-likelihood scale max(lambda_m, lambda_s) * max(path length, "
            f"T d_max) = {scale:.3g} (path length {path:.3g}) exceeds {LOGLIK_MAX:g}, beyond "
            "float32: are `fixations`, the rates (1 / length) and `d_max` in the same units?")
    num_p = len(plans)
    if plan_log_prior is None:
        logits = np.zeros((num_p,), np.float32)
    else:
        lp = _checks.array(fn, "plan_log_prior", plan_log_prior, shape="[P]", finite=False)
        if lp.shape != (num_p,):
            raise ValueError(f"{fn}: `plan_log_prior` must be [P] = [{num_p}] (one "
                             f"per plan), got shape {lp.shape}.")
        if np.any(np.isnan(lp) | (lp == np.inf)):
            raise ValueError(f"{fn}: `plan_log_prior` must be finite or -inf (a plan of "
                             f"probability 0), got {lp.tolist()[:8]}.")
        if not np.any(np.isfinite(lp)):
            raise ValueError(f"{fn}: `plan_log_prior` gives every plan probability 0 (all "
                             "-inf); at least one plan must be possible.")
        finite = np.isfinite(lp)
        logits = np.where(finite, lp - np.max(lp[finite]), -np.inf).astype(np.float32)
    f32 = jnp.asarray(f, jnp.float32)
    n_pad = int(-(-t // bucket) * bucket)
    if n_pad > t:
        f32 = jnp.concatenate([f32, jnp.broadcast_to(f32[-1:], (n_pad - t, 2))], axis=0)
    return Problem(f32, pair_prefix(f32), jnp.asarray(logits), jnp.float32(rates["lambda_m"]),
                   jnp.float32(rates["lambda_s"]), jnp.float32(rates["d_max"]), t, tuple(plans))
