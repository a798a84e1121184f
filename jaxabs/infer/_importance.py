"""Importance sampling for any NumPyro model: `Importance(model, guide).run(key, *args)`.

Letters: N importance samples (`num_samples`), B samples per chunk
(`batch_size`), C = ceil(N / B) chunks.

One sample is drawn and weighted by a single traced function: the guide (or,
by default, the model's prior) is run under `seed` + `trace`, the model is
`replay`ed against the guide's trace, and the log-weight is

    log w = sum_{observed sites s} log p(x_s | ...)          (incl. numpyro.factor)
          + sum_{latent sites s drawn by the guide} log p(z_s | ...)
          - sum_{latent guide sites s (incl. auxiliary)} log q(z_s | ...)

Latent model sites the guide does not sample are drawn from their prior
conditional, so their density cancels and is left out. That one function is
`vmap`ped over the B samples of a chunk and `lax.map`ped over the C chunks
inside one `jax.jit`; the key of sample i is `split(key, N)[i]` whatever B is,
so chunked and unchunked runs give the same samples.

References:
  Thesis Appendix A.3 (Anglican's `doquery :importance`), sec. 3.4.3 (GLIDE's
  importance sampler over fixation-program segmentations, Alg. 1).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct
from jax.sharding import NamedSharding, PartitionSpec
from numpyro import handlers

from jaxabs import _validate as _v
from jaxabs._sharding import batch_mesh, shard_batch
from jaxabs.infer._weights import (
    _weight_stats,
    resample_indices,
    weighted_mean,
    weighted_quantile,
)

__all__ = ["Importance", "ImportanceResult"]


@struct.dataclass
class ImportanceResult:
    """Weighted samples of a NumPyro model (a frozen pytree).

    `samples` holds every latent `sample` site and every `deterministic` site of
    the model (observed sites and `numpyro.factor` sites are not samples).
    """

    samples: dict[str, jax.Array]  # {site: [N, ...]}
    returns: Any  # pytree of [N, ...]: the model's return value per sample (None if none)
    log_weights: jax.Array  # [N] unnormalised log w_i = log p(x, z_i) - log q(z_i)
    log_normalized_weights: jax.Array  # [N] log p_i = log w_i - logsumexp(log w)
    ess: jax.Array  # [] effective sample size 1 / sum_i p_i^2
    log_evidence: jax.Array  # [] log Z_hat = log mean_i w_i, Z = p(x)
    log_evidence_stderr: jax.Array  # [] Monte Carlo standard error of log Z_hat
    num_masked: jax.Array  # [] int32 NaN/+inf log-weights set to -inf (nonfinite="mask")

    @property
    def num_samples(self) -> int:
        return int(self.log_weights.shape[0])

    @property
    def weights(self) -> jax.Array:
        """`[N]` normalised weights p_i (sum to 1)."""
        return jnp.exp(self.log_normalized_weights)

    def expectation(self, fn: Callable[[dict, Any], Any] | None = None, *,
                    with_stderr: bool = False) -> Any:
        """Posterior expectation `E[fn(z, ret) | x] ~= sum_i p_i fn(z_i, ret_i)`.

        Args:
          fn: maps one sample's `(sites: dict[str, array [...]], returns)` to a
            pytree of arrays; it is `vmap`ped over the N samples. Default: the
            identity on the sites, i.e. the posterior mean of every site.
          with_stderr: also return the delta-method standard errors (same tree).
        """
        if fn is None:
            values = self.samples
        else:
            values = jax.vmap(fn)(self.samples, self.returns)
        return weighted_mean(values, self.log_normalized_weights, with_stderr=with_stderr)

    def quantile(self, site: str, q: Any) -> jax.Array:
        """Weighted quantiles `[K, ...]` (or `[...]` for scalar q) of a site or `"_return"`."""
        values = self.returns if site == "_return" else self.samples.get(site)
        if values is None:
            raise ValueError(f"quantile: unknown `site` {site!r}; known: "
                             f"{sorted(self.samples)} and '_return'.")
        return weighted_quantile(values, self.log_normalized_weights, q)

    def resample(self, key: jax.Array, num_draws: int | None = None, *,
                 method: str = "systematic") -> tuple[dict[str, jax.Array], Any]:
        """Equally weighted draws `(samples {site: [M, ...]}, returns [M, ...])` (M default N)."""
        m = self.num_samples if num_draws is None else num_draws
        idx = resample_indices(key, self.log_normalized_weights, m, method=method)
        take = lambda x: jnp.take(x, idx, axis=0)
        return (jax.tree_util.tree_map(take, self.samples),
                jax.tree_util.tree_map(take, self.returns))


def _site_log_prob(site: dict) -> jax.Array:
    """Sum of the (scaled, masked) log-density of one traced `sample` site."""
    value, intermediates, scale = site["value"], site["intermediates"], site["scale"]
    if intermediates:
        log_prob = site["fn"].log_prob(value, intermediates)
    else:
        log_prob = site["fn"].log_prob(value)
    if scale is not None:
        log_prob = scale * log_prob
    return jnp.sum(log_prob)


def _as_key_array(key: jax.Array, where: str = "Importance.run") -> jax.Array:
    key = _v.check_key(where, "key", key)
    if not jnp.issubdtype(key.dtype, jax.dtypes.prng_key):
        return jax.random.wrap_key_data(key)
    return key


def _check_model_args(where: str, args: tuple, kwargs: dict) -> None:
    """Model arguments are traced: numbers, bools, None and real arrays only."""
    named = [(f"args[{i}]", a) for i, a in enumerate(args)] + [
        (f"{k}", a) for k, a in kwargs.items()]
    for name, value in named:
        for path, leaf in jax.tree_util.tree_flatten_with_path(value)[0]:
            arg = name + jax.tree_util.keystr(path)
            if isinstance(leaf, (str, bytes)) or not (
                    isinstance(leaf, (bool, int, float, np.generic, np.ndarray, jax.Array))):
                _v.fail(where, arg, "an array, a number or None (every model argument is "
                        "traced; close over other settings with functools.partial)", leaf,
                        exc=TypeError)
            kind = np.dtype(jnp.result_type(leaf)).kind if not isinstance(
                leaf, jax.Array) else np.dtype(leaf.dtype).kind
            if kind == "c" or isinstance(leaf, complex):
                _v.fail(where, arg, "real (complex data is never truncated to its real part)",
                        leaf, exc=TypeError)
            if kind not in "biuf" and not jnp.issubdtype(jnp.result_type(leaf),
                                                          jax.dtypes.prng_key):
                _v.fail(where, arg, "a real or bool array", exc=TypeError,
                        got=f"dtype {np.asarray(leaf).dtype}")


def _check_nonfinite(where: str, result: ImportanceResult, mode: str) -> None:
    if mode == "raise" and not isinstance(result.log_weights, jax.core.Tracer):
        lw = np.asarray(result.log_weights)
        bad = np.isnan(lw) | (lw == np.inf)
        if bad.any():
            raise ValueError(
                f"{where}: {int(bad.sum())} of {lw.size} log-weights are NaN or +inf (first: "
                f"sample {int(np.flatnonzero(bad)[0])}), so the weights, ESS and evidence "
                "would be NaN; fix the model/guide densities, or pass nonfinite='mask' to "
                "drop those samples (counted in `result.num_masked`).")


class Importance:
    """Importance sampling inference for NumPyro models.

    Args:
      model: a NumPyro model (callable with `sample`/`factor`/`deterministic`/
        `plate` primitives). Observed sites (`obs=`) and `numpyro.factor`
        contribute to the weights.
      guide: a NumPyro guide (proposal) with the same signature, or `None` to
        propose every latent site from the model's prior (the thesis's
        Anglican `:importance` inference). Latent model sites the guide does
        not sample are drawn from the prior. Guides with `numpyro.param`s
        (e.g. autoguides after SVI) need `params`.
      num_samples: N, the number of importance samples.
      batch_size: B, samples per vmapped chunk (default N). Chunks run one
        after another under `lax.map` inside the same jitted call, so B bounds
        the memory of intermediates (e.g. per-datum likelihoods), not of the
        returned samples.
      params: optional `{name: array}` substituted into the guide and the
        model (e.g. `svi_result.params`); passed as a traced argument.
      shard: split every chunk's B samples over all devices (`jaxabs.shard_batch`
        on the per-sample keys plus a sharding constraint inside the chunk
        loop). B must be divisible by the device count.
      nonfinite: what a NaN or `+inf` log-weight (a broken density, e.g. a guide
        with zero density where it samples) does. `"raise"` (default): `run` raises
        a `ValueError` counting them. `"mask"`: they are set to `-inf` (the sample
        gets weight 0) and counted in `result.num_masked`. `-inf` log-weights (an
        impossible sample) are always allowed. Under `jit`/`vmap` of `draw`, where
        nothing can be raised, `"raise"` leaves them in place (NaN statistics).

    Compiles once per `Importance` object and argument shapes/dtypes; `run`
    with new data of the same shapes does not recompile. Non-array settings
    of the model (Python ints that set shapes, strings) must be closed over
    (`functools.partial`), not passed to `run`: every argument is traced.

    Models whose structure depends on a discrete latent are supported in two
    ways: sample the discrete site and mask a fixed-capacity structure (see
    `jaxabs.infer.curve_fitting_model`, where the degree m selects how
    many of `max_degree + 1` weights are used), or enumerate it with
    `jaxabs.infer.enumerate_site` (one conditioned run per value; the
    structure may then change shape with the value).

    Example:
      >>> import numpyro, numpyro.distributions as dist
      >>> def model(y):
      ...     theta = numpyro.sample("theta", dist.Beta(5.0, 3.0))
      ...     numpyro.sample("y", dist.Bernoulli(theta), obs=y)
      ...     return theta > 0.7
      >>> res = Importance(model, num_samples=100_000).run(jax.random.key(0), 1.0)
      >>> p = res.expectation(lambda z, ret: ret)   # ~0.448 = 1 - BetaCDF(0.7 | 6, 3)

    References:
      Thesis Appendix A.3.2-A.3.4 and sec. 3.4.3 (Alg. 1).
    """

    def __init__(self, model: Callable, guide: Callable | None = None, *, num_samples: int,
                 batch_size: int | None = None, params: dict | None = None,
                 shard: bool = False, nonfinite: str = "raise"):
        w = "Importance"
        if not callable(model):
            raise TypeError(f"Importance: `model` must be callable; got {type(model).__name__}.")
        if guide is not None and not callable(guide):
            raise TypeError(f"Importance: `guide` must be callable or None; got "
                            f"{type(guide).__name__}.")
        num_samples = _v.check_int(w, "num_samples", num_samples, min=1)
        batch_size = _v.check_int(w, "batch_size", batch_size, min=1, allow_none=True)
        if batch_size is None:
            batch_size = num_samples
        batch_size = min(batch_size, num_samples)
        if params is not None and not isinstance(params, dict):
            _v.fail(w, "params", "a dict {name: array} or None", params, exc=TypeError)
        if params:
            for k in params:
                if not isinstance(k, str):
                    _v.fail(w, "params", "a dict with str keys", exc=TypeError,
                            got=f"key {_v.describe(k)}")
            _check_model_args(w, (), {f"params[{k!r}]": x for k, x in params.items()})
        self.model = model
        self.guide = guide
        self.num_samples = num_samples
        self.batch_size = batch_size
        self.num_chunks = math.ceil(num_samples / batch_size)
        self.params = {} if params is None else dict(params)
        self.shard = _v.check_bool(w, "shard", shard)
        self.nonfinite = _v.check_choice(w, "nonfinite", nonfinite, ("raise", "mask"))
        self._sharding = None
        if self.shard:
            mesh = batch_mesh()
            n_dev = mesh.shape["batch"]
            if batch_size % n_dev:
                raise ValueError(f"Importance: `batch_size` ({batch_size}) must be divisible by "
                                 f"the {n_dev} devices when shard=True.")
            self._sharding = NamedSharding(mesh, PartitionSpec("batch"))
        self._jit_keys = jax.jit(self._sample_keys)
        self._jit_impl = jax.jit(self._impl)

    # -- one sample ---------------------------------------------------------------------------

    def _draw_one(self, key: jax.Array, params: dict, args: tuple, kwargs: dict):
        """Draws z ~ q and returns `(sites {name: [...]}, returns, log_w [])` for one key."""
        model = handlers.substitute(self.model, data=params) if params else self.model
        log_w = jnp.zeros((), jnp.result_type(float))
        if self.guide is None:
            tracer = handlers.trace(handlers.seed(model, key))
            ret = tracer(*args, **kwargs)
            model_tr, guide_tr = tracer.trace, {}
        else:
            k_guide, k_model = jax.random.split(key)
            guide = handlers.substitute(self.guide, data=params) if params else self.guide
            guide_tr = handlers.trace(handlers.seed(guide, k_guide)).get_trace(*args, **kwargs)
            tracer = handlers.trace(handlers.replay(handlers.seed(model, k_model), guide_tr))
            ret = tracer(*args, **kwargs)
            model_tr = tracer.trace
            for site in guide_tr.values():
                if site["type"] == "sample" and not site["is_observed"]:
                    log_w = log_w - _site_log_prob(site)
        sites = {}
        for name, site in model_tr.items():
            if site["type"] == "deterministic":
                sites[name] = jnp.asarray(site["value"])
            elif site["type"] == "sample":
                if site["is_observed"]:
                    log_w = log_w + _site_log_prob(site)
                else:
                    guided = name in guide_tr and guide_tr[name]["type"] == "sample"
                    if guided:
                        log_w = log_w + _site_log_prob(site)
                    sites[name] = jnp.asarray(site["value"])
        ret = jax.tree_util.tree_map(jnp.asarray, ret)
        return sites, ret, log_w

    # -- all samples ----------------------------------------------------------------------------

    def _sample_keys(self, key: jax.Array) -> jax.Array:
        """Per-sample keys laid out `[B, C]`: sample `c * B + b` gets `split(key, N)[c * B + b]`."""
        n, b, c = self.num_samples, self.batch_size, self.num_chunks
        keys = jax.random.split(key, n)
        if c * b > n:  # pad the last chunk with copies of the last key (dropped afterwards)
            keys = jnp.concatenate([keys, jnp.repeat(keys[-1:], c * b - n, axis=0)])
        return keys.reshape(c, b).T

    def _impl(self, keys_bc: jax.Array, params: dict, args: tuple, kwargs: dict
              ) -> ImportanceResult:
        n, b, c = self.num_samples, self.batch_size, self.num_chunks
        one = lambda k: self._draw_one(k, params, args, kwargs)

        def chunk(keys_b):  # [B] -> [B, ...]
            if self._sharding is not None:
                keys_b = jax.lax.with_sharding_constraint(keys_b, self._sharding)
            return jax.vmap(one)(keys_b)

        keys_cb = keys_bc.T
        if c == 1:
            out = jax.tree_util.tree_map(lambda x: x[None], chunk(keys_cb[0]))
        else:
            out = jax.lax.map(chunk, keys_cb)  # [C, B, ...]
        out = jax.tree_util.tree_map(lambda x: x.reshape((c * b,) + x.shape[2:])[:n], out)
        sites, ret, log_w = out
        bad = jnp.isnan(log_w) | (log_w == jnp.inf)
        num_masked = jnp.zeros((), jnp.int32)
        if self.nonfinite == "mask":
            log_w = jnp.where(bad, -jnp.inf, log_w)
            num_masked = jnp.sum(bad).astype(jnp.int32)
        stats = _weight_stats(log_w)  # NaN/+inf are counted or raised by the caller
        return ImportanceResult(
            samples=sites,
            returns=ret,
            log_weights=log_w,
            log_normalized_weights=stats.log_normalized_weights,
            ess=stats.ess,
            log_evidence=stats.log_evidence,
            log_evidence_stderr=stats.log_evidence_stderr,
            num_masked=num_masked,
        )

    def draw(self, key: jax.Array, *args, **kwargs) -> ImportanceResult:
        """The pure, traceable version of `run` (no sharding): jit and vmap it freely.

        Args:
          key: PRNG key (typed `jax.random.key` or raw `PRNGKey`).
          *args, **kwargs: the model's (and guide's) arguments, all traced.

        Returns:
          `ImportanceResult` with N samples.
        """
        _check_model_args("Importance.draw", args, kwargs)
        keys = self._sample_keys(_as_key_array(key, "Importance.draw"))
        result = self._impl(keys, self.params, args, kwargs)
        _check_nonfinite("Importance.draw", result, self.nonfinite)
        return result

    def run(self, key: jax.Array, *args, **kwargs) -> ImportanceResult:
        """Draws and weights N samples in one jitted call (sharded when `shard=True`).

        Args:
          key: PRNG key.
          *args, **kwargs: the model's (and guide's) arguments, all traced
            (arrays, Python numbers, None; close over anything else).

        Returns:
          `ImportanceResult` (samples `[N, ...]`, log-weights `[N]`, ESS,
          log-evidence and its standard error).

        Raises:
          TypeError: `key` is not one PRNG key, or an argument is not a real array,
            number or None.
          ValueError: a batch of keys, or (nonfinite="raise") NaN/+inf log-weights.
        """
        _check_model_args("Importance.run", args, kwargs)
        keys = self._jit_keys(_as_key_array(key))
        if self.shard:
            keys = shard_batch(keys)
        result = self._jit_impl(keys, self.params, args, kwargs)
        _check_nonfinite("Importance.run", result, self.nonfinite)
        return result
