"""A JAX rasteriser of the cart-pole into small grayscale frames.

Letters: H image height (32), W image width (128).

The world strip `x in [-2.4, 2.4]` m (gym's track) spans the frame's width; the
cart is a box and the pole a thick segment hinged on the cart. Each pixel's
value is its approximate coverage (signed distance, one-pixel ramp), so frames
change smoothly with the state, which helps a CNN perceive it.

References: thesis sec. 4.5.1.3 (stack of 4 consecutive 32x128 grayscale frames).
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

__all__ = ["DEFAULT_SPEC", "RenderSpec", "render_frame", "pole_tip_pixel"]


class RenderSpec(NamedTuple):
    """Geometry of the rendered scene (metres) and the frame size (pixels)."""

    height: int = 32
    width: int = 128
    world_half_width: float = 2.4
    cart_half_width: float = 0.25
    cart_half_height: float = 0.1
    cart_centre_y: float = 0.1
    pivot_y: float = 0.15
    pole_length: float = 1.0  # 2 * gym's half-length
    pole_half_thickness: float = 0.04
    cart_value: float = 0.6
    pole_value: float = 1.0

    @property
    def scale(self) -> float:
        """Pixels per metre."""
        return self.width / (2.0 * self.world_half_width)


DEFAULT_SPEC = RenderSpec()


def _pixel_centres(spec: RenderSpec) -> tuple[jax.Array, jax.Array]:
    """World coordinates `(u [H, W], v [H, W])` of the pixel centres (row 0 is the top)."""
    cols = (jnp.arange(spec.width, dtype=jnp.float32) + 0.5) / spec.scale - spec.world_half_width
    rows = (spec.height - jnp.arange(spec.height, dtype=jnp.float32) - 0.5) / spec.scale
    return jnp.broadcast_to(cols[None, :], (spec.height, spec.width)), jnp.broadcast_to(
        rows[:, None], (spec.height, spec.width))


def render_frame(state: jax.Array, spec: RenderSpec = DEFAULT_SPEC) -> jax.Array:
    """Renders one frame of the cart-pole.

    Args:
        state: `[4]` state `[x, x_dot, theta, theta_dot]` (only `x`, `theta` are drawn).
        spec: scene geometry and frame size.

    Returns:
        `[H, W]` float32 frame with values in `[0, 1]`.

    Example:
        >>> render_frame(jnp.zeros(4)).shape
        (32, 128)
    """
    state = jnp.asarray(state, jnp.float32)
    if state.shape != (4,):
        raise ValueError(f"render_frame: `state` must have shape (4,), got {state.shape}.")
    x, theta = state[0], state[2]
    u, v = _pixel_centres(spec)
    px = 1.0 / spec.scale
    # Cart: signed distance to an axis-aligned box.
    dx = jnp.abs(u - x) - spec.cart_half_width
    dy = jnp.abs(v - spec.cart_centre_y) - spec.cart_half_height
    outside = jnp.sqrt(jnp.maximum(dx, 0.0) ** 2 + jnp.maximum(dy, 0.0) ** 2)
    sd_cart = outside + jnp.minimum(jnp.maximum(dx, dy), 0.0)
    # Pole: distance to the segment from the pivot to the tip, minus its half thickness.
    ax, ay = x, jnp.float32(spec.pivot_y)
    bx = ax + spec.pole_length * jnp.sin(theta)
    by = ay + spec.pole_length * jnp.cos(theta)
    wx, wy = u - ax, v - ay
    ex, ey = bx - ax, by - ay
    h = jnp.clip((wx * ex + wy * ey) / (ex * ex + ey * ey), 0.0, 1.0)
    sd_pole = jnp.sqrt((wx - h * ex) ** 2 + (wy - h * ey) ** 2) - spec.pole_half_thickness
    cover = lambda sd: jnp.clip(0.5 - sd / px, 0.0, 1.0)
    return jnp.maximum(spec.cart_value * cover(sd_cart), spec.pole_value * cover(sd_pole))


def pole_tip_pixel(state: jax.Array, spec: RenderSpec = DEFAULT_SPEC) -> jax.Array:
    """(row, col) pixel coordinates (float) of the pole's tip for `state` `[4]`."""
    x, theta = state[0], state[2]
    tip_x = x + spec.pole_length * jnp.sin(theta)
    tip_y = spec.pivot_y + spec.pole_length * jnp.cos(theta)
    col = (tip_x + spec.world_half_width) * spec.scale - 0.5
    row = spec.height - tip_y * spec.scale - 0.5
    return jnp.stack([row, col])
