"""The pi-machine (thesis ch. 5): program induction from observation traces.

Import as `from jaxabs import pimachine as pm`:

    prog = pm.parse("(accel (+ (* -4.0 x) (* -0.3 v)))")
    res = pm.induce(trace, pm.Spec(actions={"accel": 1}), key=jax.random.key(0))
    actions, thetas = pm.execute(res.program, trace)

The problem is a `pm.Spec` (actions, the function set, mode, errors, e_max); function sets
are values (`pm.THESIS_FUNCTIONS`, `pm.SR_FUNCTIONS`, `pm.function_set(...)`,
`set.extend(pm.define_function(...))`) and nothing mutates module state. How to search is
`pm.induce(..., search=pm.ThesisRules() | pm.BatchedSearch(...), config=pm.SearchConfig(...))`;
`pm.SearchState` is the same search one step at a time (its JSON is the checkpoint).
`pm.induce_batched` and `pm.regress` are thin entry points to the batched search, and
`pm.engine` holds the low-level tapes, interpreter and optimiser. `pm.to_jax(program,
variables)` is a per-step program as a pure JAX function of a symbol batch.
"""

from jaxabs.pimachine import engine as engine
from jaxabs.pimachine._batched import BatchedSearch as BatchedSearch
from jaxabs.pimachine._batched import induce_batched as induce_batched
from jaxabs.pimachine._batched import param_degree as param_degree
from jaxabs.pimachine._batched import regress as regress
from jaxabs.pimachine._dsl import MAX_DEPTH as MAX_DEPTH
from jaxabs.pimachine._dsl import MAX_TEXT as MAX_TEXT
from jaxabs.pimachine._dsl import Action as Action
from jaxabs.pimachine._dsl import Call as Call
from jaxabs.pimachine._dsl import Do as Do
from jaxabs.pimachine._dsl import Param as Param
from jaxabs.pimachine._dsl import ParseError as ParseError
from jaxabs.pimachine._dsl import Program as Program
from jaxabs.pimachine._dsl import ProgramTypeError as ProgramTypeError
from jaxabs.pimachine._dsl import Var as Var
from jaxabs.pimachine._dsl import parse as parse
from jaxabs.pimachine._functions import BUILTINS as FUNCTIONS
from jaxabs.pimachine._functions import EXTENDED_FUNCTIONS as EXTENDED_FUNCTIONS
from jaxabs.pimachine._functions import SR_FUNCTIONS as SR_FUNCTIONS
from jaxabs.pimachine._functions import THESIS_FUNCTIONS as THESIS_FUNCTIONS
from jaxabs.pimachine._functions import Function as Function
from jaxabs.pimachine._functions import FunctionSet as FunctionSet
from jaxabs.pimachine._functions import define_constant as define_constant
from jaxabs.pimachine._functions import define_function as define_function
from jaxabs.pimachine._functions import enable_extended_functions as enable_extended_functions
from jaxabs.pimachine._functions import function_set as function_set
from jaxabs.pimachine._host import DomainReport as DomainReport
from jaxabs.pimachine._host import domain_mask as domain_mask
from jaxabs.pimachine._host import domain_report as domain_report
from jaxabs.pimachine._host import numpy_eval as numpy_eval
from jaxabs.pimachine._interpreter import execute as execute
from jaxabs.pimachine._search import InductionResult as InductionResult
from jaxabs.pimachine._search import Scored as Scored
from jaxabs.pimachine._search import SearchState as SearchState
from jaxabs.pimachine._search import ThesisRules as ThesisRules
from jaxabs.pimachine._search import induce as induce
from jaxabs.pimachine._simplify import canonical_key as canonical_key
from jaxabs.pimachine._simplify import fast_key as fast_key
from jaxabs.pimachine._simplify import to_sympy as to_sympy
from jaxabs.pimachine._to_jax import to_jax as to_jax
from jaxabs.pimachine._trace import SearchConfig as SearchConfig
from jaxabs.pimachine._trace import Spec as Spec
from jaxabs.pimachine._trace import Trace as Trace

__all__ = [
    "EXTENDED_FUNCTIONS",
    "FUNCTIONS",
    "FunctionSet",
    "MAX_DEPTH",
    "MAX_TEXT",
    "SR_FUNCTIONS",
    "THESIS_FUNCTIONS",
    "Action",
    "BatchedSearch",
    "Call",
    "Do",
    "DomainReport",
    "Function",
    "InductionResult",
    "Param",
    "ParseError",
    "Program",
    "ProgramTypeError",
    "Scored",
    "SearchConfig",
    "SearchState",
    "Spec",
    "ThesisRules",
    "Trace",
    "Var",
    "canonical_key",
    "define_constant",
    "define_function",
    "domain_mask",
    "domain_report",
    "engine",
    "enable_extended_functions",
    "execute",
    "fast_key",
    "function_set",
    "induce",
    "induce_batched",
    "numpy_eval",
    "param_degree",
    "parse",
    "regress",
    "to_jax",
    "to_sympy",
]
