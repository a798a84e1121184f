"""One recorded game as a pi-machine observation trace of detected symbols and actions.

Letters: T time steps of the game, H/W/F frame height, width and stack.

The trace of thesis sec. 5.5.2: at every step t the detectors read the positions of the
agent's paddle, the opponent's paddle and the ball from the newest frame the agent sees
(and the ball's motion from the two newest frames, `pong.ball_motion`), and the action it
took is `move(theta_t)` with NOOP / RIGHT / LEFT as `move(0)`,
`move(1)`, `move(-1)` (`A = {move(theta)}`, `sigma_act = L2`, `sigma_len = 0`). When the
ball is not visible (it has left the court after a miss) its last seen position is kept.

References: thesis sec. 5.3 (observation traces), sec. 5.5.2 (Fig. 42).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from benchmarks.pong._detect import SYMBOL_NAMES, ball_motion, detect
from jaxabs.perceptor.envs.pong import Pong, action_theta

__all__ = ["GameRecord", "PongTrace", "record_game", "make_trace", "to_pm_trace"]


class GameRecord(NamedTuple):
    """One game as played (numpy arrays, cut at the end of the game)."""

    frames: np.ndarray  # [T, H, W] float32, newest frame of the stack the agent acted on
    symbols: np.ndarray  # [T, 6] float32, true state at the same steps
    actions: np.ndarray  # [T] int32, the agent's actions
    rewards: np.ndarray  # [T] float32, reward after each action
    score: int  # agent points minus opponent points at the end


class PongTrace(NamedTuple):
    """An observation trace in the pi-machine's terms (see `pm.Trace`)."""

    variables: dict[str, np.ndarray]  # name -> [T, 1] float32 detected positions (pixels)
    actions: list[str]  # [T] action names ("move")
    thetas: np.ndarray  # [T, 1] float32, theta of move(theta)


def record_game(env: Pong, policy: Callable[[jax.Array, jax.Array], jax.Array], *,
                key: jax.Array, max_steps: int | None = None) -> GameRecord:
    """Plays one game with `policy` and records what the agent saw and did.

    Args:
      env: the game.
      policy: `policy(key, obs [G, H, W, F]) -> actions [G]` (called with G = 1).
      key: PRNG key.
      max_steps: record at most this many steps (default: the env's `max_steps`).

    Returns:
      A `GameRecord` of the steps before the game ended.
    """
    limit = env.config.max_steps if max_steps is None else int(max_steps)
    if limit < 1:
        raise ValueError(f"record_game: `max_steps` must be >= 1, got {limit}.")

    @jax.jit
    def run(key):
        k_reset, k_loop = jax.random.split(key)
        s0 = env.reset(k_reset)

        def body(s, k):
            a = jnp.reshape(policy(k, s.obs[None]), ()).astype(jnp.int32)
            s2 = env.step(s, a)
            out = (s.obs[:, :, -1], s.info["symbols"], a, s2.reward, s.done)
            return s2, out

        s, outs = jax.lax.scan(body, s0, jax.random.split(k_loop, limit))
        return s.info["score"], outs

    score, (frames, symbols, actions, rewards, was_done) = jax.device_get(run(key))
    length = int(np.sum(np.asarray(was_done) < 0.5))
    return GameRecord(
        frames=np.asarray(frames[:length]),
        symbols=np.asarray(symbols[:length]),
        actions=np.asarray(actions[:length], np.int32),
        rewards=np.asarray(rewards[:length]),
        score=int(score[0] - score[1]),
    )


def _forward_fill(values: jax.Array, seen: jax.Array) -> jax.Array:
    """`values [T, D]` with rows where `seen [T]` is False replaced by the last seen row."""

    def body(last, vs):
        v, ok = vs
        new = jnp.where(ok, v, last)
        return new, new

    first = jnp.argmax(seen)  # rows before the first sighting take the first one
    _, out = jax.lax.scan(body, values[first], (values, seen))
    return out


def make_trace(record: GameRecord, *, context: str = "all") -> PongTrace:
    """Detects the symbols in every frame of a game and pairs them with the actions.

    Args:
      record: a `GameRecord` (from `record_game`).
      context: which steps to explain: `"all"`, or `"approaching"`: only the steps where the
        detected ball moves towards the agent (`ball-vx > 0`: its x grew since the previous
        frame, serves excluded), the
        thesis's question "how does the network control the paddle to hit the ball when it
        is approaching" (sec. 5.5.2).

    Returns:
      A `PongTrace` with variables `agent`, `opponent`, `ball-x`, `ball-y`, `ball-vx`,
      `ball-vy` (`pong.SYMBOL_NAMES`; `[T', 1]`, pixels and pixels per step, `y` downwards;
      the velocities are what `pong.detect_symbols` computes from the agent's frame stack,
      zero at the first step), actions `"move"` and thetas `[T', 1]` in `{-1, 0, 1}`
      (T' = T for `"all"`).
    """
    if context not in ("all", "approaching"):
        raise ValueError(f"make_trace: `context` must be 'all' or 'approaching', got "
                         f"{context!r}.")
    frames = jnp.asarray(record.frames)
    if frames.ndim != 3 or frames.shape[0] < 1:
        raise ValueError(f"make_trace: `record.frames` must be [T, H, W] with T >= 1, got "
                         f"shape {frames.shape}.")
    det = jax.vmap(detect)(frames)
    # the frame before step t's is step t-1's (the first stack repeats the first frame)
    prev = jax.tree.map(lambda a: jnp.concatenate([a[:1], a[:-1]]), det)
    motion = ball_motion(prev, det)
    pos = det.positions
    ball = _forward_fill(pos[:, 2:], det.visible[:, 2])
    pos = np.asarray(jnp.concatenate([pos[:, :2], ball, motion], axis=1), np.float32)
    thetas = np.asarray(action_theta(jnp.asarray(record.actions)), np.float32)[:, None]
    if context == "approaching":
        keep = pos[:, 4] > 0
        if not keep.any():
            raise ValueError("make_trace: the ball never approaches the agent in `record`.")
        pos, thetas = pos[keep], thetas[keep]
    variables = {name: pos[:, i : i + 1] for i, name in enumerate(SYMBOL_NAMES)}
    return PongTrace(variables=variables, actions=["move"] * int(pos.shape[0]), thetas=thetas)


def to_pm_trace(trace: PongTrace, names=None):
    """The `pm.Trace` of a `PongTrace` (needs the pi-machine core, `jaxabs.pimachine`).

    Args:
      trace: a `PongTrace`.
      names: the variables to keep (default all; `pong.POSITION_NAMES` gives the thesis's
        four position detectors).
    """
    from jaxabs import pimachine as pm

    names = list(trace.variables) if names is None else list(names)
    unknown = [n for n in names if n not in trace.variables]
    if unknown or not names:
        raise ValueError(f"to_pm_trace: `names` must be a non-empty subset of "
                         f"{list(trace.variables)}, got {names}.")
    return pm.Trace(variables={k: jnp.asarray(trace.variables[k]) for k in names},
                    actions=list(trace.actions), thetas=jnp.asarray(trace.thetas))
