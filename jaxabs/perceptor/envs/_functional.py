"""A Brax-protocol env built from three pure functions of a latent state.

Letters: O observation shape, L latent (the env's hidden state, any pytree).

`FunctionalEnv(init, step, observe, horizon=...)` turns a task written as pure
functions of a latent state into an env `pc.train` accepts: it counts steps,
truncates at `horizon` (recorded in `info["truncation"]`, not a terminal),
keeps the state absorbing after `done` (reward 0, `done` stays 1, observation
frozen) and exposes the true symbols as `info["symbols"]`.

References: thesis sec. 4.4 (the env/program/perceptor decomposition).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import jax
import jax.numpy as jnp
from brax.envs.base import Env, State

__all__ = ["FunctionalEnv"]


class FunctionalEnv(Env):
    """An env from pure functions of a latent state (Brax `Env` protocol, pure JAX).

    Args:
        init: `init(key) -> latent` (a pytree of arrays).
        step: `step(key, latent, action, t) -> (latent, reward [], terminal [] bool)`;
            `t` is the index of the step being taken (0-based int32).
        observe: `observe(latent) -> obs [*O]` float32.
        horizon: steps before truncation.
        symbols: `symbols(latent) -> [S]`, the true symbols (default: `latent["symbols"]`
            when the latent is a dict holding them, else an empty `[0]` array).
        name: shown in reprs and messages.

    Example:
        >>> env = FunctionalEnv(lambda k: {"symbols": jax.random.uniform(k, (1,))},
        ...                     lambda k, z, a, t: (z, jnp.float32(1.0), jnp.bool_(False)),
        ...                     lambda z: z["symbols"], horizon=3)
        >>> env.step(env.reset(jax.random.key(0)), jnp.int32(0)).reward.tolist()
        1.0
    """

    def __init__(self, init: Callable, step: Callable, observe: Callable, *, horizon: int,
                 symbols: Callable | None = None, name: str = "functional"):
        for arg, fn in (("init", init), ("step", step), ("observe", observe)):
            if not callable(fn):
                raise TypeError(f"FunctionalEnv: `{arg}` must be callable, got "
                                f"{type(fn).__name__}.")
        if not isinstance(horizon, int) or isinstance(horizon, bool) or horizon < 1:
            raise ValueError(f"FunctionalEnv: `horizon` must be an int >= 1, got {horizon!r}.")
        self._init, self._step, self._observe = init, step, observe
        self._symbols = symbols
        self.horizon = horizon
        self.name = name
        latent = jax.eval_shape(init, jax.random.key(0))
        self._obs_shape = tuple(jax.eval_shape(observe, latent).shape)

    def __repr__(self) -> str:
        return f"FunctionalEnv({self.name!r}, obs {self._obs_shape}, horizon {self.horizon})"

    def _truth(self, latent: Any) -> jax.Array:
        if self._symbols is not None:
            return jnp.asarray(self._symbols(latent))
        if isinstance(latent, dict) and "symbols" in latent:
            return jnp.asarray(latent["symbols"])
        return jnp.zeros((0,), jnp.float32)

    def reset(self, rng: jax.Array) -> State:
        """Draws the latent with `init` and observes it."""
        k_init, k_next = jax.random.split(rng)
        latent = self._init(k_init)
        info = {"symbols": self._truth(latent), "steps": jnp.zeros((), jnp.int32),
                "truncation": jnp.zeros((), jnp.float32), "key": jax.random.key_data(k_next)}
        return State(pipeline_state=latent, obs=jnp.asarray(self._observe(latent), jnp.float32),
                     reward=jnp.zeros((), jnp.float32), done=jnp.zeros((), jnp.float32),
                     metrics={}, info=info)

    def step(self, state: State, action: jax.Array) -> State:
        """One step; after `done` the state is absorbing (reward 0, nothing changes)."""
        was_done = state.done > 0.5
        key, k_step = jax.random.split(jax.random.wrap_key_data(state.info["key"]))
        t = state.info["steps"]
        latent, reward, terminal = self._step(k_step, state.pipeline_state, action, t)
        steps = t + 1
        trunc = (steps >= self.horizon) & ~jnp.asarray(terminal, bool)
        done = jnp.asarray(terminal, bool) | trunc
        keep = lambda old, new: jax.tree_util.tree_map(
            lambda a, b: jnp.where(was_done, a, b), old, new)
        latent = keep(state.pipeline_state, latent)
        obs = keep(state.obs, jnp.asarray(self._observe(latent), jnp.float32))
        info = dict(state.info)
        info.update(symbols=self._truth(latent), steps=jnp.where(was_done, t, steps),
                    truncation=jnp.where(was_done, state.info["truncation"],
                                         trunc.astype(jnp.float32)),
                    key=jax.random.key_data(key))
        return state.replace(
            pipeline_state=latent, obs=obs,
            reward=jnp.where(was_done, 0.0, jnp.asarray(reward, jnp.float32)).astype(jnp.float32),
            done=(was_done | done).astype(jnp.float32), info=info)

    @property
    def observation_size(self) -> tuple[int, ...]:
        return self._obs_shape

    @property
    def action_size(self) -> int:
        return 1

    @property
    def max_episode_steps(self) -> int:
        return self.horizon

    @property
    def backend(self) -> str:
        return "jax"
