"""Task programs for perceptor gradients: black boxes mapping symbols to actions.

- `lqr(K)`: the thesis's LQR program (eq. 50) as a host program (`jax.pure_callback`).
- `lqr_jax(K)`: the same program in pure JAX (the fast path).
- `lqr_gain(A, B, Q, R)`: the LQR gain via scipy's CARE solver (eq. 49).
- `cartpole_linearisation()`: the thesis's (A, B) for gym's cart-pole (eq. 47-48).
- `astar(task)` / `astar_jax(task)`: the grid world's A* planner as a host program and
  its pure-JAX twin (min-plus relaxation over the 100-state graph).
- `identity()`: "no program": the symbols are the actions (the policy-gradient baseline,
  with a categorical head as the learnt layer).
"""

from jaxabs.perceptor.programs._astar import astar as astar
from jaxabs.perceptor.programs._astar import astar_jax as astar_jax
from jaxabs.perceptor.programs._astar import plan as astar_plan
from jaxabs.perceptor.programs._identity import identity as identity
from jaxabs.perceptor.programs._lqr import THESIS_K as THESIS_K
from jaxabs.perceptor.programs._lqr import cartpole_linearisation as cartpole_linearisation
from jaxabs.perceptor.programs._lqr import lqr as lqr
from jaxabs.perceptor.programs._lqr import lqr_force_jax as lqr_force_jax
from jaxabs.perceptor.programs._lqr import lqr_gain as lqr_gain
from jaxabs.perceptor.programs._lqr import lqr_jax as lqr_jax

__all__ = ["THESIS_K", "astar", "astar_jax", "astar_plan", "cartpole_linearisation",
           "identity", "lqr", "lqr_force_jax", "lqr_gain", "lqr_jax"]
