"""The three probabilistic programs of the thesis's Appendix A, as NumPyro models.

Letters: T data points, D = max_degree + 1 polynomial weights.

- `coin_flip_model(y)`: theta ~ Beta(5, 3), y ~ Bern(theta); returns theta > 0.7
  (A.3.2, eqs. 59-62; exact p(theta > 0.7 | y = 1) = 1 - BetaCDF(0.7 | 6, 3) = 0.44823).
- `many_flips_model(ys)`: the same with ys [T] i.i.d. flips (A.3.3, eqs. 63-65; for
  [1, 0, 0, 1] the exact answer is 1 - BetaCDF(0.7 | 7, 5) = 0.21030).
- `curve_fitting_model(xs, ys)`: m ~ Poisson(2), w | m ~ N(0, I_{m+1}),
  y | m, w ~ N(c(w, m), 1) with c(w, m) = sum_{k<=m} w_k x^k (A.3.4, eqs. 66-69).

The curve-fitting model has a varying number of latent variables. Here it has
a fixed capacity: `w` always has D = max_degree + 1 entries and only the first
m + 1 enter the curve (a mask). The unused weights keep their N(0, 1) prior and
never touch the likelihood, so they integrate out and the model equals the
thesis's for every m <= max_degree; a `numpyro.factor` of -inf for
m > max_degree truncates the Poisson prior there (mass 8.3e-6 for
max_degree = 10). `curve_fitting_exact` gives the exact posterior over m
(the model is linear-Gaussian given m) and `curve_fitting_guide` a
data-informed Gaussian proposal.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import numpyro
import numpyro.distributions as dist
from scipy.special import gammaln

__all__ = [
    "coin_flip_model",
    "many_flips_model",
    "curve_fitting_model",
    "curve_fitting_data",
    "curve_fitting_true_curve",
    "curve_fitting_exact",
    "curve_fitting_guide",
    "MAX_DEGREE",
]

MAX_DEGREE = 10
_POISSON_RATE = 2.0


def coin_flip_model(y):
    """Single coin flip (A.3.2): theta ~ Beta(5, 3), y ~ Bern(theta); returns theta > 0.7.

    Args:
      y: `[]` observed outcome (1.0 = true), or None to simulate.
    """
    theta = numpyro.sample("theta", dist.Beta(5.0, 3.0))
    numpyro.sample("y", dist.Bernoulli(probs=theta), obs=y)
    return theta > 0.7


def many_flips_model(ys):
    """Several coin flips (A.3.3): theta ~ Beta(5, 3), ys_i ~ Bern(theta); returns theta > 0.7.

    Args:
      ys: `[T]` observed outcomes (1.0 = true).
    """
    theta = numpyro.sample("theta", dist.Beta(5.0, 3.0))
    with numpyro.plate("flips", jnp.shape(ys)[0]):
        numpyro.sample("ys", dist.Bernoulli(probs=theta), obs=ys)
    return theta > 0.7


def _features(xs, num_weights: int):
    """`[T, D]` monomials x^k, k = 0..D-1 (by repeated products: exact for negative x)."""
    xs = jnp.asarray(xs)
    return jnp.vander(xs, num_weights, increasing=True)


def curve_fitting_model(xs, ys=None, max_degree: int = MAX_DEGREE):
    """Polynomial regression with model selection over the degree (A.3.4, eqs. 66-69).

    Args:
      xs: `[T]` inputs.
      ys: `[T]` observed outputs, or None to simulate.
      max_degree: capacity (static: close over it with `functools.partial`
        rather than passing it to `Importance.run`).

    Returns:
      `[T]` the curve c(w, m) at `xs`.
    """
    d = max_degree + 1
    m = numpyro.sample("m", dist.Poisson(_POISSON_RATE))
    numpyro.factor("m_capacity", jnp.where(m <= max_degree, 0.0, -jnp.inf))
    w = numpyro.sample("w", dist.Normal(0.0, 1.0).expand([d]).to_event(1))
    used = jnp.arange(d) <= m  # [D]
    curve = _features(xs, d) @ jnp.where(used, w, 0.0)  # [T]
    with numpyro.plate("data", jnp.shape(xs)[0]):
        numpyro.sample("y", dist.Normal(curve, 1.0), obs=ys)
    return curve


def curve_fitting_true_curve(xs):
    """`[T]` the noiseless data curve 0.01 f(x), f(x) = -4x^3 + 3x^2 - 2x + 5 (A.3.4)."""
    xs = jnp.asarray(xs)
    return 0.01 * (-4.0 * xs**3 + 3.0 * xs**2 - 2.0 * xs + 5.0)


def curve_fitting_data(key: jax.Array, noise_std: float = 4.0):
    """The A.3.4 data set: xs = -10, -9.5, ..., 9.5 (T = 40), ys = 0.01 f(xs) + N(0, 4^2).

    Returns:
      `(xs [40], ys [40])` float32.
    """
    xs = jnp.arange(-10.0, 10.0, 0.5, dtype=jnp.float32)
    ys = curve_fitting_true_curve(xs) + noise_std * jax.random.normal(key, xs.shape)
    return xs, ys


def _gaussian_posteriors(xs, ys, max_degree: int):
    """Exact p(w_{0..m} | m, y) and log p(y | m) for every m, in float64 numpy.

    Returns:
      `(means [D, D], covs [D, D, D], log_marginals [D])`; row m holds the
      posterior of the first m + 1 weights (the rest: prior N(0, 1)).
    """
    xs = np.asarray(xs, np.float64)
    ys = np.asarray(ys, np.float64)
    d, t = max_degree + 1, xs.shape[0]
    phi_all = np.vander(xs, d, increasing=True)
    means, covs = np.zeros((d, d)), np.tile(np.eye(d), (d, 1, 1))
    log_marg = np.zeros(d)
    for m in range(d):
        phi = phi_all[:, : m + 1]
        # Scale columns for a well-conditioned Cholesky of A = I + phi^T phi.
        s = np.sqrt(1.0 + np.sum(phi**2, axis=0))
        a = (np.eye(m + 1) + phi.T @ phi) / np.outer(s, s)
        chol = np.linalg.cholesky(a)
        b = (phi.T @ ys) / s
        u = np.linalg.solve(chol, b)
        means[m, : m + 1] = np.linalg.solve(chol.T, u) / s
        a_inv = np.linalg.inv(a)
        covs[m, : m + 1, : m + 1] = a_inv / np.outer(s, s)
        # y ~ N(0, I + phi phi^T): log|I + phi phi^T| = log|A|, quad = y'y - b'A^{-1}b.
        log_det = 2.0 * np.sum(np.log(np.diag(chol))) + 2.0 * np.sum(np.log(s))
        quad = ys @ ys - u @ u
        log_marg[m] = -0.5 * (quad + log_det + t * np.log(2.0 * np.pi))
    return means, covs, log_marg


def curve_fitting_exact(xs, ys, max_degree: int = MAX_DEGREE):
    """The exact posterior over the degree m of `curve_fitting_model` (float64 numpy).

    Given m the model is linear-Gaussian: y | m ~ N(0, I + Phi_m Phi_m^T).

    Returns:
      `(log_post [D], log_evidence)`: log p(m | y) for m = 0..max_degree and
      log p(y) of the truncated model.
    """
    _, _, log_marg = _gaussian_posteriors(xs, ys, max_degree)
    ms = np.arange(max_degree + 1)
    log_prior = ms * np.log(_POISSON_RATE) - _POISSON_RATE - gammaln(ms + 1.0)
    log_joint = log_prior + log_marg
    top = np.max(log_joint)
    log_z = top + np.log(np.sum(np.exp(log_joint - top)))
    return log_joint - log_z, log_z


def curve_fitting_guide(xs, ys, max_degree: int = MAX_DEGREE, inflate: float = 1.5):
    """A data-informed proposal for `curve_fitting_model` (built once from the data).

    m is proposed from its prior truncated to 0..max_degree; w | m from the
    exact conditional posterior with its standard deviations multiplied by
    `inflate` (> 1 keeps the tails heavier than the target's); unused weights
    from their N(0, 1) prior, so they cancel in the weights. With
    `inflate = 1` every weight equals p(y, m) / q(m), the ESS is the one of
    the m proposal alone.

    Returns:
      `guide(xs, ys)`, a NumPyro guide with the model's signature.
    """
    if inflate <= 0:
        raise ValueError(f"curve_fitting_guide: `inflate` must be positive; got {inflate}.")
    means, covs, _ = _gaussian_posteriors(xs, ys, max_degree)
    chols = np.stack([np.linalg.cholesky(c) for c in covs]) * inflate
    d = max_degree + 1
    for m in range(d):  # unused weights: prior N(0, 1), not inflated
        chols[m, m + 1:, m + 1:] = np.eye(d - m - 1)
    ms = np.arange(d)
    log_prior = ms * np.log(_POISSON_RATE) - gammaln(ms + 1.0)
    means_j = jnp.asarray(means, jnp.float32)
    chols_j = jnp.asarray(chols, jnp.float32)
    logits_j = jnp.asarray(log_prior, jnp.float32)

    def guide(xs, ys=None):
        del xs, ys
        m = numpyro.sample("m", dist.Categorical(logits=logits_j))
        numpyro.sample("w", dist.MultivariateNormal(means_j[m], scale_tril=chols_j[m]))

    return guide
