"""Pong for the pi-machine's DQN experiment (thesis sec. 5.5.2, Fig. 42)."""

from jaxabs.pimachine.pong._detect import SYMBOL_NAMES as SYMBOL_NAMES
from jaxabs.pimachine.pong._detect import Detection as Detection
from jaxabs.pimachine.pong._detect import detect as detect
from jaxabs.pimachine.pong._dqn import DQNConfig as DQNConfig
from jaxabs.pimachine.pong._dqn import DQNState as DQNState
from jaxabs.pimachine.pong._dqn import QNetwork as QNetwork
from jaxabs.pimachine.pong._dqn import greedy_actions as greedy_actions
from jaxabs.pimachine.pong._dqn import load_dqn as load_dqn
from jaxabs.pimachine.pong._dqn import make_dqn as make_dqn
from jaxabs.pimachine.pong._dqn import save_dqn as save_dqn
from jaxabs.pimachine.pong._dqn import train as train
from jaxabs.pimachine.pong._env import Pong as Pong
from jaxabs.pimachine.pong._env import PongConfig as PongConfig
from jaxabs.pimachine.pong._env import action_theta as action_theta
from jaxabs.pimachine.pong._play import GameResults as GameResults
from jaxabs.pimachine.pong._play import detector_policy as detector_policy
from jaxabs.pimachine.pong._play import nearest_action as nearest_action
from jaxabs.pimachine.pong._play import play as play
from jaxabs.pimachine.pong._play import random_policy as random_policy
from jaxabs.pimachine.pong._render import render_frame as render_frame
from jaxabs.pimachine.pong._trace import GameRecord as GameRecord
from jaxabs.pimachine.pong._trace import PongTrace as PongTrace
from jaxabs.pimachine.pong._trace import make_trace as make_trace
from jaxabs.pimachine.pong._trace import record_game as record_game
from jaxabs.pimachine.pong._trace import to_pm_trace as to_pm_trace
