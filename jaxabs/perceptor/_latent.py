"""Latent-space analysis (thesis sec. 4.5.1.5): alignment, R^2, MAE, DCI disentanglement.

Letters: D samples, Z latent size, K true factors.

The LQR cost with `Q = lambda I` is invariant to rotations and scalings of the
state (eq. 51), so the perceptor's latents equal the true state only up to a
similarity transform. `align_similarity` recovers it from one labelled episode by
constrained least squares (scaled orthogonal Procrustes: `y ~ s z R`, `R` orthogonal).
The beta-VAE's latents are non-identifiable, so they get an affine probe
(`linear_probe`). DCI (Eastwood & Williams 2018) scores disentanglement and
completeness from the importance matrix of a linear regression on standardised
latents.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

__all__ = ["LinearMap", "align_similarity", "dci", "linear_probe", "mae", "r2_score"]


class LinearMap(NamedTuple):
    """`y = z @ weight + bias`."""

    weight: np.ndarray  # [Z, K]
    bias: np.ndarray  # [K]

    def __call__(self, z: np.ndarray) -> np.ndarray:
        return np.asarray(z) @ self.weight + self.bias

    def std(self, z_std: np.ndarray) -> np.ndarray:
        """Standard deviations `[D, K]` of the mapped latents for independent `z_std [D, Z]`."""
        return np.sqrt(np.asarray(z_std) ** 2 @ self.weight**2)


def align_similarity(z: np.ndarray, y: np.ndarray) -> LinearMap:
    """Least-squares `y ~ s z R` with `s > 0` and `R` orthogonal (no offset).

    Args:
        z: `[D, Z]` latents of one labelled episode.
        y: `[D, K]` true state (`Z == K`).

    Returns:
        The `LinearMap` with `weight = s R` and zero bias.
    """
    z, y = np.asarray(z, np.float64), np.asarray(y, np.float64)
    if z.shape != y.shape:
        raise ValueError(f"align_similarity: `z` {z.shape} and `y` {y.shape} must match.")
    u, sing, vt = np.linalg.svd(z.T @ y)
    rot = u @ vt
    scale = sing.sum() / max(np.sum(z**2), 1e-12)
    return LinearMap(scale * rot, np.zeros(y.shape[1]))


def linear_probe(z: np.ndarray, y: np.ndarray) -> LinearMap:
    """Affine least squares `y ~ z W + b` (the beta-VAE probe)."""
    z, y = np.asarray(z, np.float64), np.asarray(y, np.float64)
    a = np.concatenate([z, np.ones((z.shape[0], 1))], 1)
    coef, *_ = np.linalg.lstsq(a, y, rcond=None)
    return LinearMap(coef[:-1], coef[-1])


def r2_score(y: np.ndarray, pred: np.ndarray) -> np.ndarray:
    """Per-factor coefficient of determination `[K]`."""
    y, pred = np.asarray(y), np.asarray(pred)
    ss_res = np.sum((y - pred) ** 2, 0)
    ss_tot = np.sum((y - y.mean(0)) ** 2, 0)
    return 1.0 - ss_res / np.maximum(ss_tot, 1e-12)


def mae(y: np.ndarray, pred: np.ndarray) -> np.ndarray:
    """Per-factor mean absolute error `[K]`."""
    return np.mean(np.abs(np.asarray(y) - np.asarray(pred)), 0)


def _entropy(p: np.ndarray, base: int, axis: int) -> np.ndarray:
    p = np.clip(p, 1e-12, 1.0)
    return -np.sum(p * np.log(p), axis=axis) / np.log(base)


def dci(z: np.ndarray, y: np.ndarray) -> dict[str, float | np.ndarray]:
    """DCI disentanglement and completeness from linear-regression importances.

    Args:
        z: `[D, Z]` latents; y: `[D, K]` factors.

    Returns:
        `{"disentanglement": float, "completeness": float, "importance": [Z, K]}`.
    """
    z, y = np.asarray(z, np.float64), np.asarray(y, np.float64)
    zs = (z - z.mean(0)) / np.maximum(z.std(0), 1e-12)
    ys = (y - y.mean(0)) / np.maximum(y.std(0), 1e-12)
    coef, *_ = np.linalg.lstsq(zs, ys, rcond=None)
    imp = np.abs(coef) + 1e-12  # [Z, K]
    n_z, n_k = imp.shape
    dis = 1.0 - _entropy(imp / imp.sum(1, keepdims=True), n_k, 1)
    rho = imp.sum(1) / imp.sum()
    comp = 1.0 - _entropy(imp / imp.sum(0, keepdims=True), n_z, 0)
    return {"disentanglement": float(np.sum(rho * dis)), "completeness": float(np.mean(comp)),
            "importance": imp}
