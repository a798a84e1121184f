"""Perceptor gradients (thesis ch. 4): train a perceptor through a black-box program.

Import as `from jaxabs import perceptor as pc`.

- `pc.envs.CartPole()` (Brax/MJX) and `pc.envs.CartPoleTwin()` (pure JAX): gym's
  cart-pole observed through stacks of 4 rendered 32x128 frames.
- `pc.host_program(fn, action_shape, action_dtype)`: any Python callable as a program;
  `pc.programs.lqr(K)` the thesis's LQR program (eq. 50), `pc.programs.lqr_jax(K)` its
  pure-JAX twin, `pc.programs.lqr_gain(A, B, Q, R)` the gain (eq. 49).
- `pc.train(env, program, *, symbols, key, config) -> (state, history)`: Alg. 3;
  `pc.perceive(state, obs)`: perceived symbols; `pc.GaussianSymbols`,
  `pc.CategoricalSymbols`, `pc.MixedSymbols`, `pc.TrainConfig` (`pc.TrainConfig.thesis()`:
  the literal eq. 39-41).
- Grid world (sec. 4.5.2-4.5.4): `pc.ProgramEnv`, `pc.train_stacked` (stacked perceptors),
  `pc.evaluate_symbols` (confusion matrices), `pc.generate` (decoder images) and
  `pc.refine_decoder` (the decoder refitted to the perceptor's own codes).
- `pc.check_env(env)` / `pc.check_program(env, program, symbols, num_episodes=N)`: the
  protocol checks `pc.train` runs first, for checking your own env and program.
- Baselines and analysis: `pc.train_ppo` (PPO from pixels), `pc.train_beta_vae` (eq. 52),
  `pc.align_similarity`, `pc.linear_probe`, `pc.r2_score`, `pc.dci` (sec. 4.5.1.5).
"""

from jaxabs._quiet import import_quietly as _import_quietly

_import_quietly("brax.envs.base")  # before the envs import it: no MJX Warp-probe chatter

from jaxabs._host_program import HostProgram as HostProgram
from jaxabs._host_program import host_program as host_program
from jaxabs.perceptor import envs as envs
from jaxabs.perceptor import programs as programs
from jaxabs.perceptor._checks import check_env as check_env
from jaxabs.perceptor._checks import check_program as check_program
from jaxabs.perceptor._gridworld_agents import ProgramEnv as ProgramEnv
from jaxabs.perceptor._gridworld_agents import StackedConfig as StackedConfig
from jaxabs.perceptor._gridworld_agents import confusion_matrices as confusion_matrices
from jaxabs.perceptor._gridworld_agents import evaluate as evaluate_symbols
from jaxabs.perceptor._gridworld_agents import generate as generate
from jaxabs.perceptor._gridworld_agents import refine_decoder as refine_decoder
from jaxabs.perceptor._gridworld_agents import train_stacked as train_stacked
from jaxabs.perceptor._latent import LinearMap as LinearMap
from jaxabs.perceptor._latent import align_similarity as align_similarity
from jaxabs.perceptor._latent import dci as dci
from jaxabs.perceptor._latent import linear_probe as linear_probe
from jaxabs.perceptor._latent import mae as mae
from jaxabs.perceptor._latent import r2_score as r2_score
from jaxabs.perceptor._networks import PartsPerceptorNet as PartsPerceptorNet
from jaxabs.perceptor._networks import PerceptorNet as PerceptorNet
from jaxabs.perceptor._ppo import PPOConfig as PPOConfig
from jaxabs.perceptor._ppo import train_ppo as train_ppo
from jaxabs.perceptor._symbols import CategoricalSymbols as CategoricalSymbols
from jaxabs.perceptor._symbols import GaussianSymbols as GaussianSymbols
from jaxabs.perceptor._symbols import MixedSymbols as MixedSymbols
from jaxabs.perceptor._train import PerceptorState as PerceptorState
from jaxabs.perceptor._train import TrainConfig as TrainConfig
from jaxabs.perceptor._train import Trajectory as Trajectory
from jaxabs.perceptor._train import discounted_returns as discounted_returns
from jaxabs.perceptor._train import gae_advantages as gae_advantages
from jaxabs.perceptor._train import init as init
from jaxabs.perceptor._train import make_iteration as make_iteration
from jaxabs.perceptor._train import make_loss as make_loss
from jaxabs.perceptor._train import normalize_advantages as normalize_advantages
from jaxabs.perceptor._train import perceive as perceive
from jaxabs.perceptor._train import rollout as rollout
from jaxabs.perceptor._train import time_centred as time_centred
from jaxabs.perceptor._train import train as train
from jaxabs.perceptor._vae import VAEConfig as VAEConfig
from jaxabs.perceptor._vae import VAEState as VAEState
from jaxabs.perceptor._vae import train_beta_vae as train_beta_vae
from jaxabs.perceptor._vae import vae_encode as vae_encode

__all__ = [
    "check_env",
    "check_program",
    "CategoricalSymbols",
    "GaussianSymbols",
    "HostProgram",
    "LinearMap",
    "MixedSymbols",
    "PPOConfig",
    "PartsPerceptorNet",
    "PerceptorNet",
    "PerceptorState",
    "ProgramEnv",
    "StackedConfig",
    "TrainConfig",
    "Trajectory",
    "VAEConfig",
    "VAEState",
    "align_similarity",
    "confusion_matrices",
    "dci",
    "discounted_returns",
    "envs",
    "evaluate_symbols",
    "gae_advantages",
    "generate",
    "host_program",
    "init",
    "linear_probe",
    "mae",
    "make_iteration",
    "make_loss",
    "normalize_advantages",
    "perceive",
    "programs",
    "r2_score",
    "refine_decoder",
    "rollout",
    "time_centred",
    "train",
    "train_beta_vae",
    "train_ppo",
    "train_stacked",
    "vae_encode",
]
