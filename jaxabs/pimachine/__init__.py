"""The pi-machine (thesis ch. 5): program induction from observation traces.

Import as `from jaxabs import pimachine as pm`:

    prog = pm.parse("(accel (+ (* -4.0 x) (* -0.3 v)))")
    res = pm.induce(trace, pm.Spec(actions={"accel": 1}), key=jax.random.key(0))
    actions, thetas = pm.execute(res.program, trace)
"""

from jaxabs.pimachine._dsl import FUNCTIONS as FUNCTIONS
from jaxabs.pimachine._dsl import Action as Action
from jaxabs.pimachine._dsl import Call as Call
from jaxabs.pimachine._dsl import Do as Do
from jaxabs.pimachine._dsl import Function as Function
from jaxabs.pimachine._dsl import Param as Param
from jaxabs.pimachine._dsl import ParseError as ParseError
from jaxabs.pimachine._dsl import Program as Program
from jaxabs.pimachine._dsl import ProgramTypeError as ProgramTypeError
from jaxabs.pimachine._dsl import Var as Var
from jaxabs.pimachine._dsl import parse as parse
from jaxabs.pimachine._dsl import register_function as register_function
from jaxabs.pimachine._interpreter import execute as execute
from jaxabs.pimachine._search import InductionResult as InductionResult
from jaxabs.pimachine._search import Scored as Scored
from jaxabs.pimachine._search import induce as induce
from jaxabs.pimachine._trace import Spec as Spec
from jaxabs.pimachine._trace import Trace as Trace

__all__ = [
    "FUNCTIONS",
    "Action",
    "Call",
    "Do",
    "Function",
    "InductionResult",
    "Param",
    "ParseError",
    "Program",
    "ProgramTypeError",
    "Scored",
    "Spec",
    "Trace",
    "Var",
    "execute",
    "induce",
    "parse",
    "register_function",
]
