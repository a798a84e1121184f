"""Symbol detectors: the positions of the paddles and the ball, found in one frame.

Letters: H frame height, W frame width, B batch.

Each object has its own grey level in the rendered frames (`_render`), so a detector is a
mask of the pixels at that level and the mean of the masked pixel centres. The ball's motion
(`ball-vx`, `ball-vy`, pixels per agent step) is the difference of its positions in the two
newest frames of the stack the agent sees, the detector the thesis's closing remark asks for
("improved detector choices", sec. 5.5.2): the four positions alone cannot tell where the ball
is going. Pure JAX: jittable and vmappable, no host round trip.

References: thesis sec. 5.5.2 ("positions which are extracted from each frame by a
predefined detector").
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from jaxabs.perceptor.envs.pong import AGENT_VALUE, BALL_VALUE, OPPONENT_VALUE

__all__ = ["Detection", "detect", "ball_motion", "detect_symbols", "SYMBOL_NAMES",
           "POSITION_NAMES", "MOTION_NAMES", "MAX_BALL_STEP"]

# Names of the detected symbols, the memory variables of the pi-machine traces.
POSITION_NAMES = ("agent", "opponent", "ball-x", "ball-y")  # one frame (the thesis's)
MOTION_NAMES = ("ball-vx", "ball-vy")  # two frames
SYMBOL_NAMES = POSITION_NAMES + MOTION_NAMES
# The ball moves at most max_ball_speed * frame_skip = 4 pixels per agent step in x with the
# default `PongConfig`; a longer jump between two frames is a serve, not motion.
MAX_BALL_STEP = 4.5
_TOL = 0.05


class Detection(NamedTuple):
    """Detected symbols of one frame (add a leading `[B]` / `[T]` under vmap)."""

    positions: jax.Array  # [4] float32: agent_y, opponent_y, ball_x, ball_y (pixels)
    visible: jax.Array  # [3] bool: agent, opponent, ball found in the frame


def _centroid(mask: jax.Array) -> tuple[jax.Array, jax.Array, jax.Array]:
    h, w = mask.shape
    m = mask.astype(jnp.float32)
    count = jnp.sum(m)
    safe = jnp.maximum(count, 1.0)
    r = (jnp.arange(h, dtype=jnp.float32) + 0.5)[:, None]
    c = (jnp.arange(w, dtype=jnp.float32) + 0.5)[None, :]
    y = jnp.sum(m * r) / safe
    x = jnp.sum(m * c) / safe
    return x, y, count > 0


def detect(frame: jax.Array) -> Detection:
    """Finds the agent's paddle, the opponent's paddle and the ball in a frame.

    Args:
      frame: `[H, W]` float frame (or `[H, W, F]`: the newest frame, last, is used).

    Returns:
      A `Detection`. Positions are pixel-centre means of each object's pixels: within half
      a pixel of the true state for the paddles (its vertical centre) and the ball. An
      object that is not visible (the ball after a miss) gets position 0 and
      `visible = False`; `pong.make_trace` carries the last seen position forward.

    Example:
      >>> env = Pong()
      >>> s = env.reset(jax.random.key(0))
      >>> d = detect(s.obs)
      >>> d.positions.shape
      (4,)
    """
    frame = jnp.asarray(frame)
    if frame.ndim == 3:
        frame = frame[:, :, -1]
    if frame.ndim != 2:
        raise ValueError(f"detect: `frame` must be [H, W] or [H, W, F], got shape {frame.shape}.")
    _, ay, a_ok = _centroid(jnp.abs(frame - AGENT_VALUE) < _TOL)
    _, oy, o_ok = _centroid(jnp.abs(frame - OPPONENT_VALUE) < _TOL)
    bx, by, b_ok = _centroid(jnp.abs(frame - BALL_VALUE) < _TOL)
    pos = jnp.stack([ay, oy, bx, by]).astype(jnp.float32)
    return Detection(positions=pos, visible=jnp.stack([a_ok, o_ok, b_ok]))


def ball_motion(prev: Detection, cur: Detection, *, max_step: float = MAX_BALL_STEP
                ) -> jax.Array:
    """The ball's velocity `[vx, vy]` (pixels per step) between two detections.

    Zero where the ball is not visible in both frames, or where it jumped further than
    `max_step` pixels in x (a serve after a point).
    """
    d = cur.positions[..., 2:] - prev.positions[..., 2:]
    ok = prev.visible[..., 2] & cur.visible[..., 2] & (jnp.abs(d[..., 0]) <= max_step)
    return jnp.where(ok[..., None], d, 0.0).astype(jnp.float32)


def detect_symbols(obs: jax.Array, *, max_step: float = MAX_BALL_STEP) -> jax.Array:
    """All detected symbols of an observation stack, in `SYMBOL_NAMES` order.

    Args:
      obs: `[H, W, F]` frame stack (newest last, F >= 2).
      max_step: see `ball_motion`.

    Returns:
      float32 `[6]`: `detect(newest).positions` then `ball_motion(previous, newest)`.

    Example:
      >>> s = env.step(env.reset(jax.random.key(0)), jnp.int32(0))
      >>> detect_symbols(s.obs).shape
      (6,)
    """
    obs = jnp.asarray(obs)
    if obs.ndim != 3 or obs.shape[-1] < 2:
        raise ValueError(f"detect_symbols: `obs` must be a frame stack [H, W, F] with F >= 2, "
                         f"got shape {obs.shape}.")
    cur, prev = detect(obs[:, :, -1]), detect(obs[:, :, -2])
    return jnp.concatenate([cur.positions, ball_motion(prev, cur, max_step=max_step)])
