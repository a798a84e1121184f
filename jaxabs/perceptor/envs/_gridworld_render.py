"""A jitted, vmappable 2.5D renderer of the 5x5 Minecraft-like grid world.

Letters: H image height, W image width (pixels), 3 RGB channels.

The ground is seen in an oblique projection: cell `(x, y)` (x to the right,
y away from the viewer, `y = 0` the front row at the bottom of the image) is a
`cell x depth` pixel tile of textured grass (a checkerboard of two greens plus a
fixed per-pixel pattern). Objects are extruded boxes standing on their cell:
a front face `height` pixels tall and a top face above it. Boxes are painted
back to front (painter's algorithm), so an object in a nearer row occludes the
lower part of one behind it.

- the agent: a narrow blue box (taller than the wood) whose heading is shown
  by a yellow marker on its top face, shifted towards the heading, and a
  "face" stripe on its front face (centred when facing the viewer, on the
  right/left edge when facing east/west, absent when facing away);
- the wood block: a brown cube with grain stripes on its front face and rings
  on its top face;
- the goal arrow (optional, for the policy-gradient baseline of sec. 4.5.2.4):
  a red triangle painted on the goal cell's ground, pointing to the goal heading.

Headings: 0 north (+y, away from the viewer), 1 east (+x), 2 south (-y), 3 west (-x).

References: thesis sec. 4.5.2.1 (Fig. 27), 4.5.3.1 (Fig. 32).
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

__all__ = ["DEFAULT_SPEC", "GRID_SIZE", "GridRenderSpec", "render_grid"]

GRID_SIZE = 5

_SKY = (0.72, 0.82, 0.93)
_GRASS_A = (0.30, 0.62, 0.25)
_GRASS_B = (0.38, 0.70, 0.30)
_BODY = (0.15, 0.25, 0.75)
_BODY_TOP = (0.40, 0.55, 0.95)
_MARK = (1.0, 0.90, 0.10)
_FACE = (0.95, 0.75, 0.60)
_WOOD = (0.55, 0.33, 0.12)
_WOOD_DARK = (0.38, 0.22, 0.07)
_WOOD_TOP = (0.78, 0.58, 0.32)
_ARROW = (0.90, 0.10, 0.10)


class GridRenderSpec(NamedTuple):
    """Pixel geometry of the scene. The defaults give 64x64 RGB images.

    Attributes:
        cell: width of a ground cell (pixels).
        depth: on-screen depth of a ground row (pixels, the oblique foreshortening).
        agent_height: height of the agent's front face (pixels).
        wood_height: height of the wood block's front face (pixels).
        margin: empty border (pixels) on the left, right and bottom.
        ground_top: image row of the back edge of the ground (room above it for the
            objects standing on the back row).
    """

    cell: int = 12
    depth: int = 9
    agent_height: int = 13
    wood_height: int = 9
    margin: int = 2
    ground_top: int = 17

    @property
    def width(self) -> int:
        return 2 * self.margin + GRID_SIZE * self.cell

    @property
    def height(self) -> int:
        return self.ground_top + GRID_SIZE * self.depth + self.margin

    @property
    def shape(self) -> tuple[int, int, int]:
        """`(H, W, 3)`."""
        return (self.height, self.width, 3)


def _rgb(c) -> jax.Array:
    """A colour as a `[1, 1, 3]` array (broadcasts against `[H, W, 3]`)."""
    return jnp.asarray(c, jnp.float32).reshape((1, 1, 3))


def _paint(img: jax.Array, mask: jax.Array, color: jax.Array) -> jax.Array:
    """`img [H, W, 3]`, `mask [H, W]` bool, `color [1, 1, 3]` or `[H, W, 3]`."""
    return jnp.where(mask[:, :, None], color, img)


def _ground(spec: GridRenderSpec, rows: jax.Array, cols: jax.Array) -> jax.Array:
    """Textured grass on the ground, sky elsewhere: `[H, W, 3]`."""
    cx = jnp.floor((cols - spec.margin) / spec.cell)
    cy = jnp.floor((rows - spec.ground_top) / spec.depth)
    on = (cx >= 0) & (cx < GRID_SIZE) & (cy >= 0) & (cy < GRID_SIZE)
    checker = jnp.mod(cx + cy, 2.0)[:, :, None]
    grass = checker * _rgb(_GRASS_A) + (1.0 - checker) * _rgb(_GRASS_B)
    texture = 0.06 * jnp.sin(rows * 2.3 + cols * 1.1) * jnp.cos(cols * 3.7 - rows * 0.6)
    grass = grass + texture[:, :, None]
    sky = jnp.broadcast_to(_rgb(_SKY), grass.shape)
    return jnp.where(on[:, :, None], grass, sky)


def _cell_front_row(spec: GridRenderSpec, y: jax.Array) -> jax.Array:
    """Image row just below the front edge of row `y`'s ground tiles."""
    return spec.ground_top + (GRID_SIZE - y) * spec.depth


def _agent_layer(spec, rows, cols, x, y, heading):
    """Mask `[H, W]` and colours `[H, W, 3]` of the agent standing on `(x, y)`."""
    half_w = 0.3 * spec.cell
    top_d = (spec.depth * 3) // 5
    cx = spec.margin + (x + 0.5) * spec.cell
    bottom = _cell_front_row(spec, y) - 0.2 * spec.depth  # front edge of the footprint
    in_x = jnp.abs(cols + 0.5 - cx) < half_w
    front = in_x & (rows + 0.5 < bottom) & (rows + 0.5 >= bottom - spec.agent_height)
    top_lo = bottom - spec.agent_height
    top = in_x & (rows + 0.5 < top_lo) & (rows + 0.5 >= top_lo - top_d)
    # Heading marker on the top face: a small square shifted towards the heading.
    dx = jnp.array([0.0, 1.0, 0.0, -1.0])[heading]
    dy = jnp.array([1.0, 0.0, -1.0, 0.0])[heading]  # +1: away from the viewer (up)
    mx = cx + dx * 0.5 * half_w
    my = top_lo - 0.5 * top_d - dy * 0.3 * top_d
    mark = top & (jnp.abs(cols + 0.5 - mx) < 0.35 * half_w + 0.5) & (
        jnp.abs(rows + 0.5 - my) < 0.2 * top_d + 0.5)
    # "Face" stripe on the front face: centre (south), right edge (east), left (west).
    fx = cx + jnp.array([0.0, 0.7, 0.0, -0.7])[heading] * half_w
    face_on = heading != 0
    face = front & face_on & (jnp.abs(cols + 0.5 - fx) < 0.3 * half_w + 0.5) & (
        rows + 0.5 < bottom - 0.45 * spec.agent_height) & (
        rows + 0.5 >= bottom - 0.8 * spec.agent_height)
    color = jnp.broadcast_to(_rgb(_BODY), (*rows.shape, 3))
    color = _paint(color, top, _rgb(_BODY_TOP))
    color = _paint(color, mark, _rgb(_MARK))
    color = _paint(color, face, _rgb(_FACE))
    return front | top, color


def _wood_layer(spec, rows, cols, x, y):
    """Mask `[H, W]` and colours `[H, W, 3]` of a wood cube on `(x, y)`."""
    left = spec.margin + x * spec.cell + 1
    right = spec.margin + (x + 1) * spec.cell - 1
    bottom = _cell_front_row(spec, y)
    in_x = (cols >= left) & (cols < right)
    front = in_x & (rows < bottom) & (rows >= bottom - spec.wood_height)
    top = in_x & (rows < bottom - spec.wood_height) & (
        rows >= bottom - spec.wood_height - spec.depth + 1)
    grain = jnp.mod(rows - bottom, 3.0) == 0
    ring_r = jnp.abs(cols + 0.5 - 0.5 * (left + right)) + jnp.abs(
        rows + 0.5 - (bottom - spec.wood_height - 0.5 * spec.depth))
    ring = jnp.mod(jnp.floor(ring_r), 3.0) == 0
    color = jnp.broadcast_to(_rgb(_WOOD), (*rows.shape, 3))
    color = _paint(color, front & grain, _rgb(_WOOD_DARK))
    color = _paint(color, top, _rgb(_WOOD_TOP))
    color = _paint(color, top & ring, _rgb(_WOOD))
    return front | top, color


def _arrow_mask(spec, rows, cols, x, y, heading):
    """Triangle on ground cell `(x, y)` pointing to `heading`: `[H, W]` bool."""
    cx = spec.margin + (x + 0.5) * spec.cell
    cy = _cell_front_row(spec, y) - 0.5 * spec.depth
    px = (cols + 0.5 - cx) / (0.5 * spec.cell)
    py = (cy - rows - 0.5) / (0.5 * spec.depth)
    dx = jnp.array([0.0, 1.0, 0.0, -1.0])[heading]
    dy = jnp.array([1.0, 0.0, -1.0, 0.0])[heading]
    fwd = px * dx + py * dy
    lat = jnp.abs(px * dy - py * dx)
    return (fwd > -0.8) & (fwd < 0.8) & (lat < 0.6 * (0.8 - fwd))


DEFAULT_SPEC = GridRenderSpec()


def render_grid(symbols: jax.Array, goal: jax.Array | None = None,
                spec: GridRenderSpec = DEFAULT_SPEC) -> jax.Array:
    """Renders one 2.5D image of the grid world.

    Args:
        symbols: int `[3]` agent pose `[x, y, heading]` (go to pose) or `[5]`
            `[x, y, heading, x_w, y_w]` (collect wood: a wood block on `(x_w, y_w)`).
        goal: optional int `[3]` goal pose `[x, y, heading]` drawn as a red arrow
            on the ground (the policy-gradient baseline's view of the goal).
        spec: pixel geometry.

    Returns:
        `[H, W, 3]` float32 image in `[0, 1]` (64x64 with the default spec).

    Example:
        >>> render_grid(jnp.array([2, 0, 1])).shape
        (64, 64, 3)
    """
    symbols = jnp.asarray(symbols)
    if symbols.shape not in ((3,), (5,)):
        raise ValueError(f"render_grid: `symbols` must have shape (3,) or (5,), got "
                         f"{symbols.shape}.")
    symbols = symbols.astype(jnp.int32)
    rows = jnp.broadcast_to(jnp.arange(spec.height, dtype=jnp.float32)[:, None],
                            (spec.height, spec.width))
    cols = jnp.broadcast_to(jnp.arange(spec.width, dtype=jnp.float32)[None, :],
                            (spec.height, spec.width))
    img = _ground(spec, rows, cols)
    if goal is not None:
        goal = jnp.asarray(goal).astype(jnp.int32)
        if goal.shape != (3,):
            raise ValueError(f"render_grid: `goal` must have shape (3,), got {goal.shape}.")
        img = _paint(img, _arrow_mask(spec, rows, cols, goal[0], goal[1], goal[2]),
                     _rgb(_ARROW))
    x, y, heading = symbols[0], symbols[1], symbols[2]
    a_mask, a_col = _agent_layer(spec, rows, cols, x, y, heading)
    if symbols.shape[0] == 3:
        return jnp.clip(_paint(img, a_mask, a_col), 0.0, 1.0)
    w_mask, w_col = _wood_layer(spec, rows, cols, symbols[3], symbols[4])
    # Painter's algorithm: the object in the farther row (larger y) is drawn first.
    wood_far = symbols[4] > y
    far_mask = jnp.where(wood_far, w_mask, a_mask)
    far_col = jnp.where(wood_far, w_col, a_col)
    near_mask = jnp.where(wood_far, a_mask, w_mask)
    near_col = jnp.where(wood_far, a_col, w_col)
    img = _paint(_paint(img, far_mask, far_col), near_mask, near_col)
    return jnp.clip(img, 0.0, 1.0)

