"""Closing the loop (thesis sec. 6.2.2): demonstrations -> program -> perceptor, from pixels.

Import as `from jaxabs import loop`:

    demos = loop.collect(env, pc.programs.lqr_force_jax(), key=k0, num=10, length=200)
    spec = pm.Spec(actions={"force": 1}, functions=loop.LINEAR)
    res = loop.run(env, demos, spec, symbols=pc.GaussianSymbols(4), key=k1)
    print(res.program)               # the induced program, an S-expression
    res.program_fn                   # it as a JAX program (pm.to_jax), as pc.train takes

The pieces, each usable alone:

- (a) `loop.induce(demos, spec, key=..., variables=...)`: the true symbols of the
  demonstrations become a per-step `pm.Trace` (`loop.to_trace`) and `pm.induce` a program.
- (b) `pm.to_jax(program, variables)` compiles it to a pure JAX function that `pc.train`
  trains a perceptor through.
- (c) the joint loop (`loop.run` on demonstrations without symbols): `loop.pretrain` (the
  autoencoder start), then rounds of `loop.perceive_all` -> `loop.induce(symbols=...)` ->
  `loop.train_perceptor` (reward and/or agreement with the expert through the program).
"""

from jaxabs.loop._demos import check_demonstrations as check_demonstrations
from jaxabs.loop._demos import collect as collect
from jaxabs.loop._demos import flatten as flatten
from jaxabs.loop._induce import LINEAR as LINEAR
from jaxabs.loop._induce import default_search as default_search
from jaxabs.loop._induce import default_variables as default_variables
from jaxabs.loop._induce import induce as induce
from jaxabs.loop._induce import linear_law as linear_law
from jaxabs.loop._induce import to_trace as to_trace
from jaxabs.loop._run import LoopConfig as LoopConfig
from jaxabs.loop._run import LoopResult as LoopResult
from jaxabs.loop._run import relative_error as relative_error
from jaxabs.loop._run import run as run
from jaxabs.loop._train import PerceptorConfig as PerceptorConfig
from jaxabs.loop._train import evaluate as evaluate
from jaxabs.loop._train import perceive_all as perceive_all
from jaxabs.loop._train import pretrain as pretrain
from jaxabs.loop._train import train_perceptor as train_perceptor

__all__ = [
    "LINEAR",
    "LoopConfig",
    "LoopResult",
    "PerceptorConfig",
    "check_demonstrations",
    "collect",
    "default_search",
    "default_variables",
    "evaluate",
    "flatten",
    "induce",
    "linear_law",
    "perceive_all",
    "pretrain",
    "relative_error",
    "run",
    "to_trace",
    "train_perceptor",
]
