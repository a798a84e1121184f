"""Host-side basis functions of programs linear in their parameters, with a subtree cache.

The closed-form fit of `induce_batched` needs, per candidate linear in its parameters,
out(p) = phi_0 + sum_j p_j phi_j on the fit points. The jitted tape pass (`basis_values`)
runs P + 1 full passes of the tape interpreter, evaluating every function of the table at
every instruction; most of that is repeated work, since a child differs from its parent in
one leaf and shares every other subtree with it (and with its siblings).

`LinearBasis` evaluates the linear form directly, in float64 numpy: a parameter-free subtree
is one array (cached by structure for the whole search, so each distinct subtree is computed
once), a subtree holding parameters is a linear form `{slot: array}` plus a constant part,
combined by `+`, `-`, scaling `*` and protected `/` by a parameter-free side (the only ways
`param_degree <= 1` allows parameters to combine). Domain handling is that of the masked tape
interpreter: each function application is the host evaluator's `host_call` (out-of-domain
points get the protected value 0 and are flagged, `ok` False, as are values with magnitude
>= 1e15). No compile.

Letters: G candidates, P parameter slots, n fit points.

References: thesis sec. 5.4.1 (program optimisation).
"""

from __future__ import annotations

import numpy as np

from jaxabs.pimachine._dsl import Param, Var
from jaxabs.pimachine._functions import DIV_EPS, FunctionSet
from jaxabs.pimachine._host import BIG as _BIG
from jaxabs.pimachine._host import host_call

__all__ = ["LinearBasis"]



class LinearBasis:
    """Cached float64 evaluation of linear-in-parameter expressions on fixed points.

    Args:
      mem: `[V, n]` values of the memory variables at the fit points.
      var_index: variable name -> row of `mem`.
      functions: the `pm.FunctionSet` the expressions' calls name.
      max_cache: most cached parameter-free subtrees (the cache is cleared when full).
    """

    def __init__(self, mem: np.ndarray, var_index, functions: FunctionSet,
                 max_cache: int = 50_000):
        self.functions = functions
        self.mem = np.asarray(mem, np.float64)
        self.n = self.mem.shape[1]
        self.var_index = dict(var_index)
        self.max_cache = max_cache
        self.cache: dict = {}
        self.ones = np.ones(self.n)

    def _const(self, node):
        """(value [n], ok [n] bool or None) of a parameter-free subtree (cached)."""
        hit = self.cache.get(node)
        if hit is not None:
            return hit
        if isinstance(node, Var):
            out = (self.mem[self.var_index[node.name]], None)
        else:
            args = [self._const(a) for a in node.args]
            out = self._apply(node.fn, [a[0] for a in args], [a[1] for a in args])
        if len(self.cache) >= self.max_cache:
            self.cache.clear()
        self.cache[node] = out
        return out

    def _apply(self, fn, vals, oks):
        val, ok = host_call(self.functions[fn], [v.reshape(self.n, 1) for v in vals], self.n)
        for o in oks:
            if o is not None:
                ok = ok & o
        return val[:, 0], ok

    def _form(self, node, slots):
        """(constant [n], {slot: [n]}, ok [n] or None, has_params) of a subtree."""
        if isinstance(node, Param):
            j = len(slots)
            slots.append(j)
            return 0.0, {j: self.ones}, None, True
        if isinstance(node, Var) or not _has_param(node):
            v, ok = self._const(node)
            return v, {}, ok, False
        parts = [self._form(a, slots) for a in node.args]
        oks = [p[2] for p in parts if p[2] is not None]
        fn = node.fn
        with np.errstate(all="ignore"):
            if fn in ("+", "-"):
                (c0, t0, _, _), (c1, t1, _, _) = parts
                sign = 1.0 if fn == "+" else -1.0
                const = c0 + sign * c1
                terms = dict(t0)
                for j, t in t1.items():
                    terms[j] = sign * t
            elif fn in ("*", "mul"):
                lin, scale = (parts[0], parts[1]) if parts[0][3] else (parts[1], parts[0])
                if scale[3]:
                    raise ValueError(f"LinearBasis: {node} is not linear in its parameters.")
                s = scale[0]
                const = lin[0] * s
                terms = {j: t * s for j, t in lin[1].items()}
            elif fn == "/" and not parts[1][3]:
                d = parts[1][0]
                ok_d = np.abs(d) > DIV_EPS
                inv = np.where(ok_d, 1.0 / np.where(ok_d, d, 1.0), 0.0)
                const = parts[0][0] * inv
                terms = {j: t * inv for j, t in parts[0][1].items()}
                oks.append(ok_d)
            else:
                raise ValueError(f"LinearBasis: {node} is not linear in its parameters.")
            big = np.abs(const) < _BIG
            for t in terms.values():
                big &= np.abs(const + t) < _BIG
        oks.append(big)
        ok = oks[0]
        for o in oks[1:]:
            ok = ok & o
        return const, terms, ok, True

    def __call__(self, exprs, P: int):
        """Basis functions of G expressions linear in their parameters.

        Args:
          exprs: G expressions (`param_degree(e) <= 1`; parameters numbered left to right).
          P: parameter slots of the output (>= every expression's parameter count).

        Returns:
          `(phi [G, P + 1, n] float64, ok [G, n] bool, active [G, P] bool)`: phi_0 the
          parameter-free part, phi_j the coefficient of parameter j.
        """
        G = len(exprs)
        phi = np.zeros((G, P + 1, self.n))
        ok = np.ones((G, self.n), bool)
        active = np.zeros((G, P), bool)
        for g, e in enumerate(exprs):
            slots: list = []
            const, terms, o, _ = self._form(e, slots)
            if len(slots) > P:
                raise ValueError(f"LinearBasis: {e} has {len(slots)} parameters, P={P}.")
            phi[g, 0] = const
            for j, t in terms.items():
                phi[g, 1 + j] = t
            active[g, :len(slots)] = True
            if o is not None:
                ok[g] = o
        return phi, ok, active


def _has_param(node) -> bool:
    if isinstance(node, Param):
        return True
    if isinstance(node, Var):
        return False
    return any(_has_param(a) for a in node.args)
