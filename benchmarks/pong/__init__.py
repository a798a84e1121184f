"""The pi-machine's DQN experiment on Pong (thesis sec. 5.5.2, Fig. 42): experiment code.

The env is the library's (`jaxabs.perceptor.envs.pong`, re-exported here: `Pong`,
`PongConfig`: 32x32 frames, 4 stacked, frame skip 2, an opponent AI with limited speed);
this package holds the experiment around it: symbol detectors (`detect`;
`detect_symbols` adds the ball's motion), a DQN trained from pixels with a fully jitted loop
(`train`, `train_runs`, `make_dqn`, `QNetwork`), games (`play`, `random_policy`,
`detector_policy`), and one game as a pi-machine trace (`record_game`, `make_trace`,
`to_pm_trace`) whose induced programs play through `program_theta_fn`.

Example:
  >>> from benchmarks import pong
  >>> env = pong.Pong()
  >>> rec = pong.record_game(env, pong.random_policy, key=jax.random.key(0), max_steps=200)
  >>> tr = pong.make_trace(rec)   # variables agent, opponent, ball-x, ball-y, ball-vx, ball-vy
"""

from pathlib import Path as _Path

from benchmarks.pong._detect import MOTION_NAMES as MOTION_NAMES
from benchmarks.pong._detect import POSITION_NAMES as POSITION_NAMES
from benchmarks.pong._detect import SYMBOL_NAMES as SYMBOL_NAMES
from benchmarks.pong._detect import Detection as Detection
from benchmarks.pong._detect import ball_motion as ball_motion
from benchmarks.pong._detect import detect as detect
from benchmarks.pong._detect import detect_symbols as detect_symbols
from benchmarks.pong._dqn import DQNConfig as DQNConfig
from benchmarks.pong._dqn import DQNState as DQNState
from benchmarks.pong._dqn import QNetwork as QNetwork
from benchmarks.pong._dqn import greedy_actions as greedy_actions
from benchmarks.pong._dqn import learning_curve as learning_curve
from benchmarks.pong._dqn import load_dqn as load_dqn
from benchmarks.pong._dqn import make_dqn as make_dqn
from benchmarks.pong._dqn import save_dqn as save_dqn
from benchmarks.pong._dqn import train as train
from benchmarks.pong._play import GameResults as GameResults
from benchmarks.pong._play import detector_policy as detector_policy
from benchmarks.pong._play import nearest_action as nearest_action
from benchmarks.pong._play import play as play
from benchmarks.pong._play import random_policy as random_policy
from benchmarks.pong._program import PONG_FUNCTIONS as PONG_FUNCTIONS
from benchmarks.pong._program import SAT as SAT
from benchmarks.pong._program import program_theta_fn as program_theta_fn
from benchmarks.pong._trace import GameRecord as GameRecord
from benchmarks.pong._trace import PongTrace as PongTrace
from benchmarks.pong._trace import make_trace as make_trace
from benchmarks.pong._trace import record_game as record_game
from benchmarks.pong._trace import to_pm_trace as to_pm_trace
from jaxabs.perceptor.envs.pong import Pong as Pong
from jaxabs.perceptor.envs.pong import PongConfig as PongConfig
from jaxabs.perceptor.envs.pong import action_theta as action_theta
from jaxabs.perceptor.envs.pong import render_frame as render_frame

PRETRAINED_DQN = _Path(__file__).parent / "pretrained" / "dqn_pong.msgpack"
"""The DQN checkpoint shipped with jaxabs (trained on an H100; 19.4 points over 100 games)."""

__all__ = [
    "PRETRAINED_DQN",
    "DQNConfig",
    "DQNState",
    "Detection",
    "MOTION_NAMES",
    "PONG_FUNCTIONS",
    "POSITION_NAMES",
    "GameRecord",
    "GameResults",
    "Pong",
    "PongConfig",
    "PongTrace",
    "QNetwork",
    "SAT",
    "SYMBOL_NAMES",
    "action_theta",
    "ball_motion",
    "detect",
    "detect_symbols",
    "detector_policy",
    "greedy_actions",
    "learning_curve",
    "load_dqn",
    "make_dqn",
    "make_trace",
    "nearest_action",
    "play",
    "program_theta_fn",
    "random_policy",
    "record_game",
    "render_frame",
    "save_dqn",
    "to_pm_trace",
    "train",
]
