"""Environments for perceptor gradients (Brax `Env` protocol, pixel observations).

- `CartPole`: Brax `PipelineEnv` (MJX) of gym's cart-pole with gym's explicit Euler.
- `CartPoleTwin`: the same dynamics in pure JAX (fast path).
- `render_frame`: the JAX rasteriser (`[4] state -> [32, 128] frame`).
- `FunctionalEnv`: any task written as pure functions `init`, `step`, `observe`.
- `Pong` (module `pong`): a pure-JAX Atari-style Pong with stacked 32x32 frames and the true
  state in `info["symbols"]` (the pi-machine's DQN experiment lives in `benchmarks.pong`).
- `GridWorld`: the 2.5D Minecraft-like 5x5 world (`go_to_pose`, `collect_wood`), rendered
  by `render_grid`.
"""

from jaxabs.perceptor.envs._cartpole import CartPole as CartPole
from jaxabs.perceptor.envs._cartpole import CartPoleTwin as CartPoleTwin
from jaxabs.perceptor.envs._cartpole import cartpole_mjcf as cartpole_mjcf
from jaxabs.perceptor.envs._dynamics import GYM_PARAMS as GYM_PARAMS
from jaxabs.perceptor.envs._dynamics import CartPoleParams as CartPoleParams
from jaxabs.perceptor.envs._functional import FunctionalEnv as FunctionalEnv
from jaxabs.perceptor.envs._gridworld import OPTIMAL_RETURN_GO_TO_POSE as OPTIMAL_RETURN_GO_TO_POSE
from jaxabs.perceptor.envs._gridworld import GridWorld as GridWorld
from jaxabs.perceptor.envs._gridworld_render import GridRenderSpec as GridRenderSpec
from jaxabs.perceptor.envs._gridworld_render import render_grid as render_grid
from jaxabs.perceptor.envs._render import RenderSpec as RenderSpec
from jaxabs.perceptor.envs._render import pole_tip_pixel as pole_tip_pixel
from jaxabs.perceptor.envs._render import render_frame as render_frame
from jaxabs.perceptor.envs.pong import Pong as Pong
from jaxabs.perceptor.envs.pong import PongConfig as PongConfig

__all__ = ["CartPole", "CartPoleParams", "CartPoleTwin", "FunctionalEnv", "GYM_PARAMS",
           "GridRenderSpec", "GridWorld", "OPTIMAL_RETURN_GO_TO_POSE", "Pong", "PongConfig",
           "RenderSpec", "cartpole_mjcf", "pole_tip_pixel", "render_frame", "render_grid"]
