"""OpenAI-gym CartPole physics in JAX: parameters, explicit Euler step, reset, termination.

State vector `s = [x, x_dot, theta, theta_dot]` (gym's order and signs: `x` to the
right, `theta` from the upright, positive leaning right). Action 1 pushes right
with +10 N, action 0 pushes left with -10 N.

References: thesis sec. 4.5.1 (the cart-pole of OpenAI gym, eq. 46); gym's
`CartPoleEnv` (Barto, Sutton & Anderson 1983).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import jax
import jax.numpy as jnp

__all__ = ["CartPoleParams", "GYM_PARAMS", "accelerations", "euler_step", "sample_initial_state",
           "terminated", "action_to_force"]


class CartPoleParams(NamedTuple):
    """Physical constants of gym's CartPole (SI units)."""

    gravity: float = 9.8
    masscart: float = 1.0
    masspole: float = 0.1
    length: float = 0.5  # half the pole's length (centre of mass height)
    force_mag: float = 10.0
    tau: float = 0.02  # seconds per step
    x_threshold: float = 2.4
    theta_threshold: float = 12 * 2 * math.pi / 360  # 12 degrees
    reset_scale: float = 0.05
    max_steps: int = 200


GYM_PARAMS = CartPoleParams()


def action_to_force(action: jax.Array, params: CartPoleParams = GYM_PARAMS) -> jax.Array:
    """Gym's discrete action (1 right, 0 left; any value > 0.5 counts as 1) to a force in N."""
    action = jnp.asarray(action)
    return jnp.where(action > 0.5, params.force_mag, -params.force_mag).astype(jnp.float32)


def accelerations(state: jax.Array, force: jax.Array,
                  params: CartPoleParams = GYM_PARAMS) -> tuple[jax.Array, jax.Array]:
    """Gym's closed-form accelerations of the cart and the pole.

    Args:
        state: `[4]` state `[x, x_dot, theta, theta_dot]`.
        force: `[]` horizontal force on the cart (N).
        params: physical constants.

    Returns:
        `(x_acc, theta_acc)`, two scalars.
    """
    _, _, theta, theta_dot = state[0], state[1], state[2], state[3]
    total_mass = params.masspole + params.masscart
    polemass_length = params.masspole * params.length
    cos, sin = jnp.cos(theta), jnp.sin(theta)
    temp = (force + polemass_length * theta_dot**2 * sin) / total_mass
    theta_acc = (params.gravity * sin - cos * temp) / (
        params.length * (4.0 / 3.0 - params.masspole * cos**2 / total_mass))
    x_acc = temp - polemass_length * theta_acc * cos / total_mass
    return x_acc, theta_acc


def euler_step(state: jax.Array, x_acc: jax.Array, theta_acc: jax.Array,
               params: CartPoleParams = GYM_PARAMS) -> jax.Array:
    """Gym's explicit Euler update (positions advance with the *old* velocities).

    Args:
        state: `[4]` state at time t.
        x_acc, theta_acc: accelerations at time t.
        params: physical constants (`tau` is the step).

    Returns:
        `[4]` state at time t + tau.
    """
    x, x_dot, theta, theta_dot = state[0], state[1], state[2], state[3]
    tau = params.tau
    return jnp.stack([x + tau * x_dot, x_dot + tau * x_acc,
                      theta + tau * theta_dot, theta_dot + tau * theta_acc]).astype(state.dtype)


def sample_initial_state(key: jax.Array, params: CartPoleParams = GYM_PARAMS) -> jax.Array:
    """Gym's reset: each state variable uniform in `[-0.05, 0.05]`. Returns `[4]` float32."""
    return jax.random.uniform(key, (4,), jnp.float32, -params.reset_scale, params.reset_scale)


def terminated(state: jax.Array, params: CartPoleParams = GYM_PARAMS) -> jax.Array:
    """Gym's failure test: `|x| > 2.4` or `|theta| > 12 degrees`. Returns a `[]` bool."""
    return (jnp.abs(state[0]) > params.x_threshold) | (jnp.abs(state[2]) > params.theta_threshold)
