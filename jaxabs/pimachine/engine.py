"""The pi-machine's low-level engine: tapes, the interpreter and the batched optimiser.

`pm.induce` is built on these; they are public for benchmarks and for users who drive the
interpreter themselves (throughput measurements, custom searches). Their signatures may
change faster than `pm`'s top level.

- `Capacity`, `Tape`, `encode`, `stack_encoded`, `measure`, `bucket`: programs as padded
  postfix tapes (`_tape`).
- `EvalConfig`, `TraceArrays`, `make_trace_arrays`, `gather_vars`, `run_tape` (with the
  optional validity channel), `evaluate`: the JAX interpreter and the loss (eq. 55, 58).
- `OptConfig`, `OptResult`, `optimise`, `value_and_grads`, `snap`, `trace_count`: the vmapped
  AdaGrad optimiser with variable snapping (sec. 5.4.1-5.4.2).
- `host_call`: the float64 host evaluator of one function application.

Example:
  >>> from jaxabs.pimachine import engine
  >>> cap = engine.Capacity(K=1, N=16, S=8, P=8, V=8, W=1)
  >>> enc = engine.encode(pm.parse("(y (* 2.0 x))"), cap, functions=pm.THESIS_FUNCTIONS,
  ...                     var_index={"x": 0}, var_dims={"x": 1}, action_index={"y": 0})
"""

from jaxabs.pimachine._host import host_call as host_call
from jaxabs.pimachine._interpreter import EvalConfig as EvalConfig
from jaxabs.pimachine._interpreter import TraceArrays as TraceArrays
from jaxabs.pimachine._interpreter import evaluate as evaluate
from jaxabs.pimachine._interpreter import gather_vars as gather_vars
from jaxabs.pimachine._interpreter import make_trace_arrays as make_trace_arrays
from jaxabs.pimachine._interpreter import run_tape as run_tape
from jaxabs.pimachine._optimise import OptConfig as OptConfig
from jaxabs.pimachine._optimise import OptResult as OptResult
from jaxabs.pimachine._optimise import optimise as optimise
from jaxabs.pimachine._optimise import snap as snap
from jaxabs.pimachine._optimise import trace_count as trace_count
from jaxabs.pimachine._optimise import value_and_grads as value_and_grads
from jaxabs.pimachine._tape import Capacity as Capacity
from jaxabs.pimachine._tape import Tape as Tape
from jaxabs.pimachine._tape import bucket as bucket
from jaxabs.pimachine._tape import encode as encode
from jaxabs.pimachine._tape import measure as measure
from jaxabs.pimachine._tape import stack_encoded as stack_encoded

__all__ = ["Capacity", "EvalConfig", "OptConfig", "OptResult", "Tape", "TraceArrays",
           "bucket", "encode", "evaluate", "gather_vars", "host_call", "make_trace_arrays",
           "measure", "optimise", "run_tape", "snap", "stack_encoded", "trace_count",
           "value_and_grads"]
