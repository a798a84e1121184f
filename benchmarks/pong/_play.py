"""Playing whole games with any policy, vectorised over games.

Letters: G games, H/W/F frame height, width and stack.

References: thesis sec. 5.5.2 (scores over 100 games).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import NamedTuple

import jax
import jax.numpy as jnp

from benchmarks.pong._detect import detect_symbols
from jaxabs.perceptor.envs.pong import NUM_ACTIONS, THETAS, Pong

__all__ = ["GameResults", "play", "nearest_action", "random_policy", "detector_policy"]

# policy(key, obs [G, H, W, F]) -> actions [G] int32
Policy = Callable[[jax.Array, jax.Array], jax.Array]


class GameResults(NamedTuple):
    """Outcome of G games."""

    score: jax.Array  # [G] int32, agent points minus opponent points
    points: jax.Array  # [G, 2] int32, agent and opponent points
    steps: jax.Array  # [G] int32, steps played


def nearest_action(theta: jax.Array) -> jax.Array:
    """The greedy action of a `move(theta)` program: the action whose theta is nearest.

    `theta [...]` -> int32 `[...]` (0 NOOP for `|theta| < 1/2`, 1 for `theta >= 1/2`, 2 for
    `theta <= -1/2`).
    """
    theta = jnp.asarray(theta, jnp.float32)
    ref = jnp.asarray(THETAS, jnp.float32).reshape((1,) * theta.ndim + (len(THETAS),))
    return jnp.argmin(jnp.abs(theta[..., None] - ref), axis=-1).astype(jnp.int32)


def random_policy(key: jax.Array, obs: jax.Array) -> jax.Array:
    """Uniformly random actions `[G]`."""
    return jax.random.randint(key, obs.shape[:1], 0, NUM_ACTIONS).astype(jnp.int32)


def detector_policy(theta_fn: Callable[[jax.Array], jax.Array], *,
                    mode: str = "nearest") -> Policy:
    """The policy of a `move(theta)` program on detected symbols.

    Args:
      theta_fn: `theta_fn(symbols [G, 6]) -> theta [G]` on the detectors' output
        `[agent, opponent, ball-x, ball-y, ball-vx, ball-vy]` (`pong.detect_symbols`, see
        `pong.SYMBOL_NAMES`); any JAX function,
        or a host program wrapped by `jaxabs.host_program`.
      mode: `"nearest"`: the greedy policy over the game's three actions (the action whose
        theta is nearest, `nearest_action`); `"sign"`: move(sign(theta)) (bang-bang: the
        direction the program points to, at full speed); `"continuous"`: the program's own
        action `move(theta)` with its real theta (play it with `play(..., continuous=True)`).

    Returns:
      `policy(key, obs [G, H, W, F])` -> actions `[G]` int32 (or thetas `[G]` float32).
    """

    def policy(key, obs):
        del key
        pos = jax.vmap(detect_symbols)(obs)
        theta = jnp.reshape(theta_fn(pos), (obs.shape[0],)).astype(jnp.float32)
        if mode == "continuous":
            return theta
        if mode == "sign":
            theta = jnp.sign(theta)
        return nearest_action(theta)

    if mode not in ("nearest", "sign", "continuous"):
        raise ValueError(f"detector_policy: `mode` must be 'nearest', 'sign' or 'continuous', "
                         f"got {mode!r}.")
    return policy


def play(env: Pong, policy: Policy, *, key: jax.Array, num_games: int,
         max_steps: int | None = None, continuous: bool = False) -> GameResults:
    """Plays `num_games` games to the end (or `max_steps`), all games in one batch.

    Args:
      env: the game.
      policy: `policy(key, obs [G, H, W, F]) -> actions [G]` (jittable).
      key: PRNG key (serves and the policy's randomness).
      num_games: G.
      max_steps: stop after this many steps (default: the env's `max_steps`).
      continuous: the policy returns thetas of `move(theta)` (`Pong.step_move`) instead of
        action indices.

    Returns:
      `GameResults` of the G games.

    Example:
      >>> res = play(Pong(PongConfig(points_to_win=2)), random_policy,
      ...            key=jax.random.key(0), num_games=4)
      >>> res.score.shape
      (4,)
    """
    if num_games < 1:
        raise ValueError(f"play: `num_games` must be >= 1, got {num_games}.")
    limit = env.config.max_steps if max_steps is None else int(max_steps)

    @jax.jit
    def run(key):
        k_reset, k_loop = jax.random.split(key)
        state = jax.vmap(env.reset)(jax.random.split(k_reset, num_games))

        def cond(carry):
            s, t, _ = carry
            return (t < limit) & jnp.any(s.done < 0.5)

        def body(carry):
            s, t, k = carry
            k, k_pol = jax.random.split(k)
            a = policy(k_pol, s.obs)
            step = env.step_move if continuous else env.step
            return jax.vmap(step)(s, a), t + 1, k

        s, _, _ = jax.lax.while_loop(cond, body, (state, jnp.zeros((), jnp.int32), k_loop))
        pts = s.info["score"]
        return GameResults(pts[:, 0] - pts[:, 1], pts, s.info["steps"])

    return run(key)
