"""Cart-pole environments with pixel observations: a Brax/MJX env and its pure-JAX twin.

Letters: H frame height (32), W frame width (128), F stacked frames (4).

Both follow Brax's `Env` protocol (`reset(key) -> State`, `step(state, action)
-> State`) and OpenAI gym's CartPole conventions:

- `state.info["symbols"]` is the true state `[x, x_dot, theta, theta_dot]` (float32 `[4]`);
- action 1 (any value > 0.5) pushes right with 10 N, action 0 pushes left;
- reset draws every state variable uniformly in `[-0.05, 0.05]`;
- an episode ends when `|x| > 2.4`, `|theta| > 12 deg` or after 200 steps; reward is
  1 per step taken, including the last;
- after `done` the state is *absorbing*: it no longer changes, reward is 0 and
  `done` stays 1 (so summing rewards over a fixed horizon gives gym's return);
- `state.obs` is the stack of the last 4 rendered frames, `[32, 128, 4]` float32 in
  `[0, 1]` (newest last); at reset the first frame is repeated.

`CartPole` integrates with gym's explicit Euler scheme on accelerations computed
by MuJoCo-MJX from an MJCF model with gym's masses and inertia (MuJoCo's own
Euler is semi-implicit and drifts from gym). `CartPoleTwin` uses gym's closed-form
accelerations; the two agree to float32 round-off.

References: thesis sec. 4.5.1 (eq. 46), Fig. 23.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from brax.envs.base import Env, PipelineEnv, State

from jaxabs.perceptor.envs._dynamics import (
    GYM_PARAMS,
    CartPoleParams,
    accelerations,
    action_to_force,
    euler_step,
    sample_initial_state,
    terminated,
)
from jaxabs.perceptor.envs._render import DEFAULT_SPEC, RenderSpec, render_frame

__all__ = ["CartPole", "CartPoleTwin", "cartpole_mjcf"]

NUM_FRAMES = 4


def cartpole_mjcf(params: CartPoleParams = GYM_PARAMS) -> str:
    """MJCF text of gym's cart-pole with explicit inertials, no damping, limits or contacts.

    The pole is a uniform rod of length `2 l` with its centre of mass `l` above the
    hinge and moment of inertia `I = m (2 l)^2 / 12` about it; the actuator maps a
    control in `[-1, 1]` to `force_mag` newtons on the cart.
    """
    m, half = params.masspole, params.length
    inertia = m * (2 * half) ** 2 / 12.0
    return f"""
<mujoco model="gym_cartpole">
  <option timestep="{params.tau}" gravity="0 0 {-params.gravity}" integrator="Euler">
    <flag contact="disable"/>
  </option>
  <worldbody>
    <body name="cart" pos="0 0 0">
      <joint name="slider" type="slide" axis="1 0 0" limited="false" damping="0" armature="0"/>
      <inertial pos="0 0 0" mass="{params.masscart}" diaginertia="0.01 0.01 0.01"/>
      <geom type="box" size="0.25 0.1 0.1" contype="0" conaffinity="0" mass="0"/>
      <body name="pole" pos="0 0 0">
        <joint name="hinge" type="hinge" axis="0 1 0" limited="false" damping="0" armature="0"/>
        <inertial pos="0 0 {half}" mass="{m}" diaginertia="{inertia} {inertia} 1e-6"/>
        <geom type="capsule" fromto="0 0 0 0 0 {2 * half}" size="0.04" contype="0" conaffinity="0"
              mass="0"/>
      </body>
    </body>
  </worldbody>
  <actuator>
    <motor joint="slider" gear="{params.force_mag}" ctrlrange="-1 1" ctrllimited="true"/>
  </actuator>
</mujoco>
"""


class _PixelCartPoleMixin:
    """Shared gym conventions: rendering, frame stacking, termination, absorbing done."""

    params: CartPoleParams
    render_spec: RenderSpec

    def _render(self, symbols: jax.Array) -> jax.Array:
        return render_frame(symbols, self.render_spec)

    def _first_state(self, pipeline_state, symbols: jax.Array) -> State:
        if getattr(self, "observation", "pixels") == "state":
            obs = symbols
        else:
            obs = jnp.repeat(self._render(symbols)[:, :, None], NUM_FRAMES, axis=2)
        info = {"symbols": symbols, "steps": jnp.zeros((), jnp.int32),
                "truncation": jnp.zeros((), jnp.float32)}
        return State(pipeline_state=pipeline_state, obs=obs, reward=jnp.zeros((), jnp.float32),
                     done=jnp.zeros((), jnp.float32), metrics={}, info=info)

    def _next_state(self, state: State, pipeline_state, symbols: jax.Array) -> State:
        was_done = state.done > 0.5
        steps = state.info["steps"] + 1
        term = terminated(symbols, self.params)
        trunc = (steps >= self.params.max_steps) & ~term
        done = term | trunc
        if getattr(self, "observation", "pixels") == "state":
            obs = symbols
        else:
            obs = jnp.concatenate([state.obs[:, :, 1:], self._render(symbols)[:, :, None]],
                                  axis=2)
        keep = lambda old, new: jax.tree_util.tree_map(
            lambda a, b: jnp.where(was_done, a, b), old, new)
        pipeline_state, symbols, obs = keep((state.pipeline_state, state.info["symbols"],
                                             state.obs), (pipeline_state, symbols, obs))
        info = dict(state.info)
        info.update(symbols=symbols, steps=jnp.where(was_done, state.info["steps"], steps),
                    truncation=jnp.where(was_done, state.info["truncation"],
                                         trunc.astype(jnp.float32)))
        return state.replace(
            pipeline_state=pipeline_state, obs=obs,
            reward=jnp.where(was_done, 0.0, 1.0).astype(jnp.float32),
            done=jnp.where(was_done | done, 1.0, 0.0).astype(jnp.float32), info=info)

    @property
    def observation_size(self) -> tuple[int, ...]:
        """Observation shape `(H, W, F)` = `(32, 128, 4)` (or `(4,)` for the state view)."""
        if getattr(self, "observation", "pixels") == "state":
            return (4,)
        return (self.render_spec.height, self.render_spec.width, NUM_FRAMES)

    @property
    def action_size(self) -> int:
        """One discrete action (0 left, 1 right)."""
        return 1

    @property
    def max_episode_steps(self) -> int:
        return self.params.max_steps


class CartPoleTwin(_PixelCartPoleMixin, Env):
    """Pure-JAX cart-pole with gym's closed-form dynamics and pixel observations.

    `state.pipeline_state` is `None`; the physical state lives in
    `state.info["symbols"]`. Identical dynamics to `CartPole` (the MJX env), but
    cheaper: the fast path for tests, baselines and quick benchmarks.
    `observation="state"` observes the true state `[4]` instead of pixels (no rendering);
    `force="continuous"` takes the force itself (newtons, clipped to `+-force_mag`) as the
    action instead of gym's left/right.

    Example:
        >>> env = CartPoleTwin()
        >>> s = env.step(env.reset(jax.random.key(0)), jnp.int32(1))
        >>> s.obs.shape, s.info["symbols"].shape
        ((32, 128, 4), (4,))
    """

    def __init__(self, params: CartPoleParams = GYM_PARAMS,
                 render_spec: RenderSpec = DEFAULT_SPEC, *, observation: str = "pixels",
                 force: str = "discrete"):
        if observation not in ("pixels", "state"):
            raise ValueError(f"CartPoleTwin: `observation` must be 'pixels' or 'state', got "
                             f"{observation!r}.")
        if force not in ("discrete", "continuous"):
            raise ValueError(f"CartPoleTwin: `force` must be 'discrete' or 'continuous', got "
                             f"{force!r}.")
        self.params = params
        self.render_spec = render_spec
        self.observation = observation
        self.force = force

    def reset(self, rng: jax.Array) -> State:
        """Samples an initial state (uniform in +-0.05). Returns a Brax `State`."""
        return self._first_state(None, sample_initial_state(rng, self.params))

    def step(self, state: State, action: jax.Array) -> State:
        """One gym step (explicit Euler, dt 0.02) under action 0 (left) or 1 (right)."""
        s = state.info["symbols"]
        a = jnp.reshape(action, ())
        if self.force == "continuous":
            f = jnp.clip(a.astype(jnp.float32), -self.params.force_mag, self.params.force_mag)
        else:
            f = action_to_force(a)
        x_acc, theta_acc = accelerations(s, f, self.params)
        return self._next_state(state, None, euler_step(s, x_acc, theta_acc, self.params))

    @property
    def backend(self) -> str:
        return "jax"


class CartPole(_PixelCartPoleMixin, PipelineEnv):
    """Brax `PipelineEnv` (backend `mjx`) of gym's cart-pole, observed through pixels.

    MJX computes the accelerations of the MJCF model (`cartpole_mjcf`) at the
    current state and control; the state then advances with gym's explicit Euler
    update (`x += dt x_dot`, `x_dot += dt x_acc`, ...). The pipeline state's
    `qpos/qvel` are the new state; its kinematic fields (`x`, `xd`, `xpos`...) are
    those of the state the accelerations were computed at (one step behind).

    Example:
        >>> env = CartPole()
        >>> s = jax.jit(env.step)(jax.jit(env.reset)(jax.random.key(0)), jnp.int32(0))
        >>> s.obs.shape
        (32, 128, 4)
    """

    def __init__(self, params: CartPoleParams = GYM_PARAMS,
                 render_spec: RenderSpec = DEFAULT_SPEC, backend: str = "mjx"):
        if backend != "mjx":
            raise ValueError(f"CartPole: `backend` must be 'mjx', got {backend!r}.")
        import warnings

        from brax.io import mjcf  # noqa: PLC0415 (heavy import, only for this env)

        with warnings.catch_warnings():
            warnings.simplefilter("ignore", UserWarning)
            sys = mjcf.loads(cartpole_mjcf(params))
        super().__init__(sys, backend=backend, n_frames=1)
        self.params = params
        self.render_spec = render_spec

    def __fingerprint__(self):
        """What determines this env (its MJX system is built from `params`)."""
        return (self.params, self.render_spec, self.backend)

    @staticmethod
    def _symbols(pipeline_state) -> jax.Array:
        q, qd = pipeline_state.qpos, pipeline_state.qvel
        return jnp.stack([q[0], qd[0], q[1], qd[1]]).astype(jnp.float32)

    def reset(self, rng: jax.Array) -> State:
        """Samples an initial state (uniform in +-0.05). Returns a Brax `State`."""
        s = sample_initial_state(rng, self.params)
        with jax.numpy_rank_promotion("allow"):  # MJX broadcasts ranks internally
            ps = self.pipeline_init(jnp.stack([s[0], s[2]]), jnp.stack([s[1], s[3]]))
        return self._first_state(ps, s)

    def pipeline_step(self, pipeline_state, action: jax.Array):
        """Gym's explicit Euler step on MJX accelerations; `action` is the control `[1]`."""
        from mujoco import mjx  # noqa: PLC0415

        data = pipeline_state.replace(ctrl=action)
        with jax.numpy_rank_promotion("allow"):  # MJX broadcasts ranks internally
            data = mjx.forward(self.sys, data)
        dt = self.sys.opt.timestep
        qpos = data.qpos + dt * data.qvel
        qvel = data.qvel + dt * data.qacc
        return data.replace(qpos=qpos, qvel=qvel, q=qpos, qd=qvel)

    def step(self, state: State, action: jax.Array) -> State:
        """One gym step (dt 0.02) under action 0 (left) or 1 (right)."""
        ctrl = jnp.where(jnp.reshape(action, (1,)) > 0.5, 1.0, -1.0).astype(jnp.float32)
        ps = self.pipeline_step(state.pipeline_state, ctrl)
        return self._next_state(state, ps, self._symbols(ps))

    @property
    def dt(self) -> float:
        return float(self.params.tau)

    @property
    def backend(self) -> str:
        return "mjx"



