"""Importance sampling for NumPyro models: weighted samples, ESS and log-evidence.

`Importance(model, guide=None, num_samples=N, batch_size=B).run(key, *args)` draws
N samples from the guide (default: the model's prior), weights them by the model
and returns an `ImportanceResult` (samples of every latent site and of the
return value, log-weights, ESS, log-evidence with its Monte Carlo standard
error). `enumerate_site` sums a discrete site exactly. The thesis's Appendix A
models (coin flips, curve fitting with model selection) are included as
examples with exact answers.

Example:
  >>> import jax
  >>> from jaxabs import infer
  >>> res = infer.Importance(infer.coin_flip_model, num_samples=100_000).run(
  ...     jax.random.key(0), 1.0)
  >>> p, se = res.expectation(lambda z, ret: ret, with_stderr=True)  # 0.448 +- 0.002
"""

from jaxabs.infer._enumerate import EnumeratedResult as EnumeratedResult
from jaxabs.infer._enumerate import enumerate_site as enumerate_site
from jaxabs.infer._examples import MAX_DEGREE as MAX_DEGREE
from jaxabs.infer._examples import coin_flip_model as coin_flip_model
from jaxabs.infer._examples import curve_fitting_data as curve_fitting_data
from jaxabs.infer._examples import curve_fitting_exact as curve_fitting_exact
from jaxabs.infer._examples import curve_fitting_guide as curve_fitting_guide
from jaxabs.infer._examples import curve_fitting_model as curve_fitting_model
from jaxabs.infer._examples import curve_fitting_true_curve as curve_fitting_true_curve
from jaxabs.infer._examples import many_flips_model as many_flips_model
from jaxabs.infer._importance import Importance as Importance
from jaxabs.infer._importance import ImportanceResult as ImportanceResult
from jaxabs.infer._weights import WeightStats as WeightStats
from jaxabs.infer._weights import resample_indices as resample_indices
from jaxabs.infer._weights import weight_stats as weight_stats
from jaxabs.infer._weights import weighted_mean as weighted_mean
from jaxabs.infer._weights import weighted_quantile as weighted_quantile

__all__ = [
    "MAX_DEGREE",
    "EnumeratedResult",
    "Importance",
    "ImportanceResult",
    "WeightStats",
    "coin_flip_model",
    "curve_fitting_data",
    "curve_fitting_exact",
    "curve_fitting_guide",
    "curve_fitting_model",
    "curve_fitting_true_curve",
    "enumerate_site",
    "many_flips_model",
    "resample_indices",
    "weight_stats",
    "weighted_mean",
    "weighted_quantile",
]
