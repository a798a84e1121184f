"""A per-step program as a pure JAX function of a symbol batch (the closed loop's bridge).

`to_jax(program, variables)` compiles an induced per-step program `(act expr)` into
`fn(symbols [B, d]) -> actions [B]` (scalar actions) or `[B, D]` (vector actions), with the
columns of `symbols` laid out in the order of `variables`. The function is traced once per
input shape, jit/vmap/grad-able, and computes what `pm.execute` computes on the same memory:
every value is held at the program's padded width W and masked to its dimension after each
function, as the tape interpreter does, with the same `Function.impl`s.

Letters: B batch, d total symbol columns, W padded width, D action dimension.

References: thesis sec. 5.3 (a program maps variables and parameters to actions), sec. 6.2.2
(joining program induction and perceptor gradients).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence

import jax
import jax.numpy as jnp
import numpy as np

from jaxabs._validate import fail
from jaxabs.pimachine._dsl import Action, Call, Param, Program, ProgramTypeError, Var, expr_dim
from jaxabs.pimachine._dsl import check_symbol as _check_symbol
from jaxabs.pimachine._functions import BUILTINS, as_function_set

__all__ = ["to_jax"]

_W = "pm.to_jax"


def _layout(variables) -> dict[str, tuple[int, int]]:
    """`variables` (names, or name -> dimension) as name -> (first column, dimension)."""
    if isinstance(variables, (str, bytes)) or not isinstance(variables, (Sequence, Mapping)):
        fail(_W, "variables", "a sequence of variable names (one column each) or a dict "
             "name -> dimension (consecutive columns)", variables, exc=TypeError)
    items = variables.items() if isinstance(variables, Mapping) else ((v, 1) for v in variables)
    out, col = {}, 0
    for name, dim in items:
        _check_symbol(_W, "variables", name)
        if name in out:
            fail(_W, "variables", "distinct names", name)
        if isinstance(dim, bool) or not isinstance(dim, (int, np.integer)) or dim < 1:
            fail(_W, f"variables[{name!r}]", "a dimension >= 1 (int)", dim)
        out[name] = (col, int(dim))
        col += int(dim)
    if not out:
        fail(_W, "variables", "at least one variable name", variables)
    return out


def to_jax(program: Program, variables, *, functions=None) -> Callable[[jax.Array], jax.Array]:
    """An induced per-step program as a pure JAX function `symbols [B, d] -> actions`.

    Args:
      program: a per-step `pm.Program`, `(act expr)` (sequence programs `(do ...)` read
        memory at statement k's step and are not a function of one symbol batch: refused).
      variables: the symbols' columns: a sequence of names (one scalar column each, in order)
        or a dict name -> dimension (consecutive columns, in the dict's order). Every variable
        the program reads must be among them; columns the program does not read are ignored.
      functions: the `pm.FunctionSet` the program's calls name (default: every built-in, as
        `pm.execute`).

    Returns:
      `fn(symbols)` with `symbols [B, d]` (or `[d]`, giving one action), returning `[B]` float32
      for a scalar action and `[B, D]` for a D-dimensional one. Pure: jit, vmap and grad apply
      (gradients flow through every built-in; outside a protected function's domain the
      gradient is that of its protected value, 0). `fn.program` and `fn.variables` record what
      it was built from; `fn.name` is the program's text (for `pc.train`'s messages).

    Raises:
      TypeError / ValueError: a non-program, a sequence program, an unknown variable or a
        function outside `functions` (both `pm.ProgramTypeError`, naming the sub-expression);
        at call time, `symbols` of the wrong width or rank.

    Example:
      >>> fn = pm.to_jax(pm.parse("(force (+ (* -2.0 x) (* 0.5 v)))"), ["x", "v"])
      >>> fn(jnp.array([[1.0, 2.0]])).tolist()
      [-1.0]
    """
    if not isinstance(program, Program):
        fail(_W, "program", "a pm.Program (pm.parse(text) or pm.induce(...).program)", program,
             exc=TypeError)
    if not isinstance(program.root, Action):
        fail(_W, "program", "a per-step program (act expr); a sequence (do ...) reads memory "
             "at each statement's own step and has no symbol-batch form", str(program))
    fs = BUILTINS if functions is None else as_function_set(functions, _W)
    layout = _layout(variables)
    dims = {name: d for name, (_, d) in layout.items()}
    for n in _nodes(program.root.arg):
        if isinstance(n, Var) and n.name not in layout:
            raise ProgramTypeError(f"{_W}: the program reads variable `{n.name}`, which is not "
                                   f"in `variables` ({', '.join(layout)})", n)
    try:
        out_dim = expr_dim(program.root.arg, dims, fs)  # type-checks every call
    except ProgramTypeError as e:
        raise ProgramTypeError(f"{_W}: {e}") from None
    width = max([out_dim, *dims.values(), *(p.dim for p in program.params())])
    n_cols = sum(dims.values())
    table = {n.fn: fs[n.fn] for n in _nodes(program.root.arg) if isinstance(n, Call)}
    dim_of = {}
    for n in _nodes(program.root.arg):  # each node's dimension, once (children first)
        if isinstance(n, Call):
            dim_of[id(n)] = int(table[n.fn].type_rule(tuple(_dim(a, dim_of, dims)
                                                            for a in n.args)))
    lanes = np.arange(width)

    def pad(x):
        return jnp.pad(x, [(0, 0)] * (x.ndim - 1) + [(0, width - x.shape[-1])])

    def ev(node, sym):
        if isinstance(node, Var):
            c, d = layout[node.name]
            return pad(sym[:, c:c + d])
        if isinstance(node, Param):
            v = jnp.asarray(np.pad(np.asarray(node.value, np.float32), (0, width - node.dim)))
            return jnp.broadcast_to(v, (sym.shape[0], width))
        f = table[node.fn]
        arg_dims = tuple(jnp.int32(_dim(a, dim_of, dims)) for a in node.args)
        if f.arity == 0:
            val = f.impl(jnp.zeros((sym.shape[0], width), jnp.float32), arg_dims)
        else:
            val = f.impl(*[ev(a, sym) for a in node.args], arg_dims)
        keep = jnp.asarray(lanes < dim_of[id(node)], jnp.float32)
        return val * keep[None, :]

    def fn(symbols):
        s = jnp.asarray(symbols)
        if not jnp.issubdtype(s.dtype, jnp.floating) and not jnp.issubdtype(s.dtype, jnp.integer):
            fail(_W + " program", "symbols", "a real array [B, d]", s.dtype, exc=TypeError)
        single = s.ndim == 1
        if s.ndim not in (1, 2) or s.shape[-1] != n_cols:
            fail(_W + " program", "symbols", f"an array [B, {n_cols}] (columns "
                 f"{', '.join(layout)})", got=f"shape {tuple(s.shape)}")
        s = s.astype(jnp.float32)[None] if single else s.astype(jnp.float32)
        out = ev(program.root.arg, s)[:, :out_dim]
        out = out[:, 0] if out_dim == 1 else out
        return out[0] if single else out

    fn.program = program
    fn.variables = tuple(layout)
    fn.name = str(program)
    return fn


def _dim(node, dim_of, dims) -> int:
    if isinstance(node, Var):
        return dims[node.name]
    if isinstance(node, Param):
        return node.dim
    return dim_of[id(node)]


def _nodes(node):
    """Expression nodes, children before parents (postorder), iteratively."""
    out, stack = [], [(node, False)]
    while stack:
        n, done = stack.pop()
        if done or not isinstance(n, Call):
            out.append(n)
            continue
        stack.append((n, True))
        stack.extend((a, False) for a in reversed(n.args))
    return out
