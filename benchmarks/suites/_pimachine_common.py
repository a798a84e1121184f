"""Shared trace generators for the pi-machine suites (physics traces, tower demonstrations)."""

from __future__ import annotations

import numpy as np

from jaxabs import pimachine as pm

__all__ = ["simulate_oscillator", "simulate_pendulum", "tower_demo", "CUBE_SIZE"]

CUBE_SIZE = 1.0


def _rk4(f, y0, dt, n, sub=10):
    ys = [np.asarray(y0, np.float64)]
    y = ys[0]
    h = dt / sub
    for _ in range(n - 1):
        for _ in range(sub):
            k1 = f(y)
            k2 = f(y + 0.5 * h * k1)
            k3 = f(y + 0.5 * h * k2)
            k4 = f(y + h * k3)
            y = y + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        ys.append(y)
    return np.stack(ys)


def _trace(x, v, acc, noise, rng):
    def noisy(a):
        rms = np.sqrt(np.mean(a ** 2))
        return a + noise * rms * rng.standard_normal(a.shape)
    if noise > 0:
        x, v, acc = noisy(x), noisy(v), noisy(acc)
    T = len(x)
    return pm.Trace({"x": x, "v": v}, ["accel"] * T, acc)


def simulate_oscillator(k1, k2, *, x0=1.0, v0=0.0, T=100, dt=0.01, noise=0.0, rng=None):
    """x'' = k1 x + k2 x' for T steps at 1/dt Hz; noise is a fraction of each signal's RMS."""
    ys = _rk4(lambda y: np.array([y[1], k1 * y[0] + k2 * y[1]]), [x0, v0], dt, T)
    x, v = ys[:, 0], ys[:, 1]
    return _trace(x, v, k1 * x + k2 * v, noise, rng or np.random.default_rng(0))


def simulate_pendulum(g_over_l, *, damping=0.0, theta0=0.2, T=100, dt=0.01, noise=0.0,
                      rng=None):
    """theta'' = -(g/L) sin(theta) - damping * theta' (x = theta, v = theta')."""
    def f(y):
        return np.array([y[1], -g_over_l * np.sin(y[0]) - damping * y[1]])
    ys = _rk4(f, [theta0, 0.0], dt, T)
    x, v = ys[:, 0], ys[:, 1]
    return _trace(x, v, -g_over_l * np.sin(x) - damping * v, noise, rng or np.random.default_rng(0))


def tower_demo(rng, *, n_cubes=6, order=None, offset=None, noise=0.01, width=10.0):
    """A 2D tower-building demonstration: pick each cube and place it on the previous one.

    Cubes (size 1) stand on the table at distinct random x positions. The first cube of the
    build order is the base; each next one is picked and placed above the previous one at
    `offset` (the person's habit, e.g. [-0.05, 1.17]) plus Gaussian placement noise.

    Returns:
      `(trace, order, offset)`: the `pm.Trace` (memory `cube-i-loc` [T, 2] before each of the
      T = 2 (n_cubes - 1) actions), the build order (cube numbers) and the offset used.
    """
    if order is None:
        order = list(rng.permutation(n_cubes) + 1)
    if offset is None:
        offset = np.array([rng.uniform(-0.1, 0.1), CUBE_SIZE + rng.uniform(0.05, 0.25)])
    slots = rng.choice(int(width), size=n_cubes, replace=False)
    pos = {i + 1: np.array([slots[i] + 0.5 + rng.uniform(-0.2, 0.2), 0.5 * CUBE_SIZE])
           for i in range(n_cubes)}
    mem, actions, thetas = [], [], []
    for prev, cube in zip(order[:-1], order[1:], strict=True):
        mem.append({k: v.copy() for k, v in pos.items()})
        actions.append("pick")
        thetas.append(pos[cube] + noise * rng.standard_normal(2))
        mem.append({k: v.copy() for k, v in pos.items()})
        actions.append("place")
        target = pos[prev] + offset + noise * rng.standard_normal(2)
        thetas.append(target)
        pos[cube] = target
    variables = {f"cube-{i}-loc": np.stack([m[i] for m in mem]) for i in range(1, n_cubes + 1)}
    return pm.Trace(variables, actions, np.stack(thetas)), order, offset
