"""The rasteriser draws the cart and the pole where the state says."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxabs import perceptor as pc
from jaxabs.testing import check_jit_vmap

SPEC = pc.envs.RenderSpec()


def _pole_pixels(frame):
    return np.argwhere(np.asarray(frame) > 0.8)  # the pole is 1.0, the cart 0.6


@pytest.mark.parametrize("x, theta", [(0.0, 0.0), (1.0, 0.15), (-1.5, -0.2), (0.3, 0.5)])
def test_pole_centroid_where_the_state_says(x, theta):
    frame = pc.envs.render_frame(jnp.array([x, 0.0, theta, 0.0]))
    assert frame.shape == (32, 128) and frame.dtype == jnp.float32
    pix = _pole_pixels(frame)
    assert len(pix) > 10
    # Midpoint of the pole in pixel coordinates.
    mid_x = x + 0.5 * SPEC.pole_length * np.sin(theta)
    mid_y = SPEC.pivot_y + 0.5 * SPEC.pole_length * np.cos(theta)
    col = (mid_x + SPEC.world_half_width) * SPEC.scale - 0.5
    row = SPEC.height - mid_y * SPEC.scale - 0.5
    centroid = pix.mean(0)
    np.testing.assert_allclose(centroid, [row, col], atol=1.0)
    tip = np.asarray(pc.envs.pole_tip_pixel(jnp.array([x, 0.0, theta, 0.0])))
    r, c = np.round(tip - 0.5 * (tip - [row, col]) / 13.0).astype(int)  # just inside the tip
    assert float(frame[min(r, 31), c]) > 0.5


def test_cart_where_the_state_says():
    row = int(SPEC.height - SPEC.cart_centre_y * SPEC.scale)  # a row through the cart only
    for x in (-1.0, 0.0, 1.7):
        frame = np.asarray(pc.envs.render_frame(jnp.array([x, 0.0, 0.0, 0.0])))
        cols = np.argwhere(frame[row] > 0.3)[:, 0]
        col = (x + SPEC.world_half_width) * SPEC.scale - 0.5
        assert abs(cols.mean() - col) < 1.0
        width = 2 * SPEC.cart_half_width * SPEC.scale
        assert abs(len(cols) - width) <= 2
        np.testing.assert_allclose(frame[row, cols[1:-1]], SPEC.cart_value, atol=1e-6)


def test_leaning_right_draws_right():
    left = _pole_pixels(pc.envs.render_frame(jnp.array([0.0, 0.0, -0.2, 0.0])))[:, 1].mean()
    right = _pole_pixels(pc.envs.render_frame(jnp.array([0.0, 0.0, 0.2, 0.0])))[:, 1].mean()
    assert right > 64 > left


def test_values_in_unit_interval_and_smooth(key):
    states = jax.random.uniform(key, (16, 4), minval=-2.0, maxval=2.0)
    frames = jax.vmap(pc.envs.render_frame)(states)
    assert float(frames.min()) >= 0.0 and float(frames.max()) <= 1.0
    a = pc.envs.render_frame(jnp.array([0.0, 0.0, 0.0, 0.0]))
    b = pc.envs.render_frame(jnp.array([0.01, 0.0, 0.0, 0.0]))
    assert 0 < float(jnp.abs(a - b).max()) < 0.5  # sub-pixel motion changes the frame a little


def test_render_jit_vmap(key):
    s = jax.random.uniform(key, (3, 4), minval=-1.0, maxval=1.0)
    check_jit_vmap(pc.envs.render_frame, [(s[0],), (s[1],), (s[2],)], atol=2e-5)


def test_render_bad_shape():
    with pytest.raises(ValueError, match="state"):
        pc.envs.render_frame(jnp.zeros(3))
