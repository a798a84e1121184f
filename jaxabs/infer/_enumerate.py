"""Exact enumeration of one discrete latent site, importance sampling for the rest.

Letters: V enumerated values, N importance samples per value.

For each value v the model (and guide) are `condition`ed on `site = v`, so
`log Z_v` estimates `log p(x, site = v)` (the site's prior mass is an observed
term of the weight), and `p(site = v | x) = Z_v / sum_u Z_u`. Each value is a
separate `Importance` run with a concrete value, so the model's structure may
change shape with v (e.g. `w ~ N(0, I_{m+1})`, as in the thesis's Anglican
query of A.3.4); it compiles once per value. With `vectorized=True` the value
is a traced array instead and all values run in one jitted `vmap` (one
compile; the model must then use the value only through array operations,
e.g. masks, as `curve_fitting_model` does).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax.scipy.special import logsumexp
from numpyro import handlers

from jaxabs import _validate as _v
from jaxabs.infer._importance import (
    Importance,
    ImportanceResult,
    _as_key_array,
    _check_model_args,
    _check_nonfinite,
)

__all__ = ["EnumeratedResult", "enumerate_site"]


class EnumeratedResult(NamedTuple):
    """Per-value evidence estimates of an enumerated discrete site."""

    values: np.ndarray  # [V] the enumerated values
    log_joint_evidence: jax.Array  # [V] log Z_v ~= log p(x, site = v)
    log_joint_evidence_stderr: jax.Array  # [V] Monte Carlo standard error of log Z_v
    log_probs: jax.Array  # [V] log p(site = v | x) (normalised over the V values)
    log_evidence: jax.Array  # [] log sum_v Z_v ~= log p(x) (site restricted to the values)
    log_evidence_stderr: jax.Array  # [] its standard error (delta method)
    results: tuple[ImportanceResult, ...]  # [V] the conditioned runs (N samples each)


def enumerate_site(key: jax.Array, model: Callable, site: str, values: Sequence, *args,
                   guide: Callable | None = None, num_samples: int,
                   batch_size: int | None = None, vectorized: bool = False,
                   nonfinite: str = "raise", **kwargs) -> EnumeratedResult:
    """Enumerates `site` over `values`, importance sampling the other latents per value.

    Args:
      key: PRNG key (split over the values).
      model: NumPyro model with a discrete sample site `site`.
      site: the site's name.
      values: V concrete values (Python or numpy scalars) of the site; its
        support outside `values` is left out (a truncation).
      *args, **kwargs: the model's arguments.
      guide: optional guide for the remaining latents (conditioned the same way).
      num_samples, batch_size: as for `Importance`, per value.
      vectorized: run all values in one jitted vmap with the value traced
        (fixed-structure models only; see the module docstring).
      nonfinite: NaN/+inf log-weights: "raise" (default) or "mask", as for `Importance`.

    Returns:
      `EnumeratedResult`; `exp(log_probs)` is the posterior over the site.
    """
    w = "enumerate_site"
    key = _as_key_array(key, w)
    if not isinstance(site, str) or not site:
        _v.fail(w, "site", "a non-empty str (a sample site's name)", site, exc=TypeError)
    if isinstance(values, (str, bytes)):
        _v.fail(w, "values", "a 1D sequence of numbers", values, exc=TypeError)
    values = _v.check_array(w, "values", values, kind="any", allow_empty=True)
    values = np.asarray(values)
    if values.ndim != 1 or values.shape[0] < 1:
        raise ValueError(f"enumerate_site: `values` must be a non-empty 1D sequence; got shape "
                         f"{values.shape}.")
    vectorized = _v.check_bool(w, "vectorized", vectorized)
    _check_model_args(w, args, kwargs)
    keys = jax.random.split(key, values.shape[0])
    if vectorized:
        results = _run_vectorized(keys, model, guide, site, values, args, kwargs,
                                  num_samples=num_samples, batch_size=batch_size,
                                  nonfinite=nonfinite)
        for r in results:
            _check_nonfinite(w, r, nonfinite)
    else:
        results = []
        for i, v in enumerate(values):
            data = {site: v}
            cond_guide = None if guide is None else handlers.condition(guide, data=data)
            imp = Importance(handlers.condition(model, data=data), cond_guide,
                             num_samples=num_samples, batch_size=batch_size,
                             nonfinite=nonfinite)
            results.append(imp.run(keys[i], *args, **kwargs))
    if site in results[0].samples:
        raise ValueError(f"enumerate_site: site {site!r} is still latent after conditioning.")
    log_z = jnp.stack([r.log_evidence for r in results])
    se = jnp.stack([r.log_evidence_stderr for r in results])
    total = logsumexp(log_z)
    rel = jnp.exp(2.0 * (log_z - total))
    return EnumeratedResult(
        values=values,
        log_joint_evidence=log_z,
        log_joint_evidence_stderr=se,
        log_probs=log_z - total,
        log_evidence=total,
        log_evidence_stderr=jnp.sqrt(jnp.sum(rel * jnp.square(se))),
        results=tuple(results),
    )


def _conditioned_on_first_arg(fn: Callable, site: str) -> Callable:
    def conditioned(value, *args, **kwargs):
        with handlers.condition(data={site: value}):
            return fn(*args, **kwargs)

    return conditioned


def _run_vectorized(keys, model, guide, site, values, args, kwargs, *, num_samples,
                    batch_size, nonfinite) -> list[ImportanceResult]:
    cond_guide = None if guide is None else _conditioned_on_first_arg(guide, site)
    imp = Importance(_conditioned_on_first_arg(model, site), cond_guide,
                     num_samples=num_samples, batch_size=batch_size, nonfinite=nonfinite)
    draw = jax.jit(jax.vmap(lambda k, v: imp.draw(k, v, *args, **kwargs)))
    stacked = draw(keys, jnp.asarray(values))
    return [jax.tree_util.tree_map(lambda x, i=i: x[i], stacked) for i in range(values.shape[0])]
