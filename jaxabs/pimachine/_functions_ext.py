"""The richer function set: elementwise multiply, protected divide, sin, cos, exp, log, sqrt,
square, cube and named constants (pi), plus `define_function` for users' own functions.

`import jaxabs.pimachine` registers only the thesis's `+`, `-`, `*`;
`enable_extended_functions()` registers these (so thesis-mode programs, error messages and
results are unchanged unless the richer set is asked for).

Every function here is *total*: for every finite input its value and its gradient are finite,
so NaN/inf never reach the optimiser, even through the interpreter's unselected branches (the
tape interpreter evaluates every function at every instruction and selects one; a `log(0)` in
an unselected branch would otherwise poison the gradient with `0 * inf`). Outside its domain
a function returns a protected value (0, the "double-where" trick: the input is first replaced
by a safe point so neither branch produces inf), and the point is *flagged*: `DOMAINS` holds
each function's domain predicate, which the masked evaluator (`pm.domain_mask`,
`pm.induce_batched`) uses to drop flagged points from the fit and to charge them a penalty,
and which `pm.domain_report` turns into a diagnostic.

| name | arity | type rule | domain (else protected value 0) |
|---|---|---|---|
| `mul` | 2 | equal dimensions, elementwise | total |
| `/` | 2 | like `*`: equal dims, or one side scalar | abs(denominator) > 1e-6 |
| `sin`, `cos` | 1 | dimension-preserving | total |
| `exp` | 1 | dimension-preserving | x <= 30 (value clipped: no float32 overflow) |
| `log` | 1 | dimension-preserving | x > 1e-30 |
| `sqrt` | 1 | dimension-preserving | x >= 0 |
| `square`, `cube` | 1 | dimension-preserving | total |
| `pi` | 0 | scalar constant, written `(pi)` | total |

Letters: W padded vector width; `[...]` any leading axes (time steps).

References: thesis sec. 5.3 (the function set F of the DSL is a parameter of the method).
"""

from __future__ import annotations

import math
from collections.abc import Callable

import jax.numpy as jnp
import numpy as np

from jaxabs.pimachine._dsl import FUNCTIONS, Function, register_function

__all__ = ["DOMAINS", "EXTENDED_FUNCTIONS", "SR_FUNCTIONS", "define_function",
           "define_constant", "enable_extended_functions", "disable_extended_functions",
           "unregister_function", "DIV_EPS", "EXP_MAX", "domain_ok"]

DIV_EPS = 1e-6
EXP_MAX = 30.0
LOG_MIN = 1e-30

# name -> domain predicate `(*args [..., W], dims) -> bool [..., W]` (True: inside the domain)
DOMAINS: dict[str, Callable] = {}


def _same(dims):
    if len(set(dims)) != 1:
        raise ValueError("needs arguments of equal dimension")
    return dims[0]


def _unary(dims):
    return dims[0]


def _scalar0(dims):
    return 1


def _broadcast_rule(dims):
    a, b = dims
    if a == b or b == 1:
        return a
    if a == 1:
        return b
    raise ValueError("needs a scalar argument or two arguments of equal dimension")


def _bcast(a, b, dims):
    """Broadcasts a scalar side ([..., :1]) against a vector side (padded width W)."""
    a = jnp.where(dims[0] == 1, jnp.broadcast_to(a[..., :1], a.shape), a)
    b = jnp.where(dims[1] == 1, jnp.broadcast_to(b[..., :1], b.shape), b)
    return a, b


# ----------------------------------------------------------------------------- impls
def _div_impl(a, b, dims):
    a, b = _bcast(a, b, dims)
    ok = jnp.abs(b) > DIV_EPS
    return jnp.where(ok, a / jnp.where(ok, b, 1.0), 0.0)


def _div_domain(a, b, dims):
    _, b = _bcast(a, b, dims)
    return jnp.abs(b) > DIV_EPS


def _div_np(a, b):
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.asarray(a, np.float64) / np.asarray(b, np.float64)


def _exp_impl(x, dims):
    return jnp.exp(jnp.minimum(x, EXP_MAX))


def _log_impl(x, dims):
    ok = x > LOG_MIN
    return jnp.where(ok, jnp.log(jnp.where(ok, x, 1.0)), 0.0)


def _sqrt_impl(x, dims):
    ok = x > 1e-20  # sqrt(0) = 0 with a finite (zero) gradient
    return jnp.where(ok, jnp.sqrt(jnp.where(ok, x, 1.0)), 0.0)


def _np_errstate(fn):
    def wrapped(*args):
        with np.errstate(all="ignore"):
            return fn(*[np.asarray(a, np.float64) for a in args])
    return wrapped


def define_function(name: str, fn: Callable, arity: int, *,
                    type_rule: str | Callable = "same", numpy_fn: Callable | None = None,
                    domain: Callable | None = None, safe_value: float = 1.0,
                    commutative: bool = False) -> Function:
    """Registers a user function from a plain elementwise JAX callable (no interpreter edits).

    The callable works on arrays of any shape (`fn(x)` or `fn(a, b)`); this wraps it into the
    registry's padded-vector form, makes it total (inputs outside `domain` are replaced by
    `safe_value` before the call and the output there is 0, so value and gradient stay finite)
    and records `domain` for the masked loss and `pm.domain_report`.

    Args:
      name: the DSL symbol (must be new).
      fn: JAX-traceable elementwise callable of `arity` arrays.
      arity: 1 or 2.
      type_rule: `"same"` (all arguments of one dimension, the output too), `"broadcast"`
        (like `*`: a scalar side broadcasts), or a callable `dims -> out_dim` raising
        `ValueError` on bad dimensions.
      numpy_fn: numpy version for reference checks (default: `fn` on numpy arrays).
      domain: optional elementwise predicate of the same arguments, True inside the domain.
      safe_value: a point inside the domain substituted for out-of-domain inputs.
      commutative: the search skips mirrored argument orders.

    Returns:
      The registered `pm.Function`.

    Example:
      >>> pm.define_function("softplus", jax.nn.softplus, 1)
      >>> pm.parse("(y (softplus (* 2.0 x)))")
    """
    if not isinstance(name, str) or not name:
        raise TypeError(f"define_function: `name` must be a non-empty str, got {name!r}.")
    if not callable(fn):
        raise TypeError(f"define_function: `fn` must be callable, got {type(fn).__name__}.")
    if arity not in (1, 2):
        raise ValueError(f"define_function: `arity` must be 1 or 2, got {arity}.")
    if type_rule == "same":
        rule = _same if arity == 2 else _unary
    elif type_rule == "broadcast":
        if arity != 2:
            raise ValueError("define_function: `type_rule='broadcast'` needs arity 2.")
        rule = _broadcast_rule
    elif callable(type_rule):
        rule = type_rule
    else:
        raise ValueError(f"define_function: `type_rule` must be 'same', 'broadcast' or a "
                         f"callable, got {type_rule!r}.")

    def impl(*args):
        *xs, dims = args
        if arity == 2:
            xs = list(_bcast(xs[0], xs[1], dims))
        if domain is None:
            return fn(*xs)
        ok = domain(*xs)
        safe = [jnp.where(ok, x, safe_value) for x in xs]
        return jnp.where(ok, fn(*safe), 0.0)

    def dom(*args):
        *xs, dims = args
        if arity == 2:
            xs = list(_bcast(xs[0], xs[1], dims))
        return domain(*xs)

    f = register_function(Function(name, arity, rule, impl,
                                   _np_errstate(numpy_fn or (lambda *a: np.asarray(fn(*a)))),
                                   commutative=commutative))
    if domain is not None:
        DOMAINS[name] = dom
    return f


def _add(fn: Function):
    _BUILTINS[fn.name] = fn


def _constant(name, v):
    return Function(name, 0, _scalar0, lambda a0, dims: jnp.full_like(a0, v),
                    lambda: np.array([v]))


def define_constant(name: str, value: float) -> Function:
    """Registers a named scalar constant, written `(name)` in programs (not optimised).

    Example:
      >>> pm.define_constant("g0", 9.81); str(pm.parse("(y (* (g0) m))"))
    """
    if not isinstance(name, str) or not name:
        raise TypeError(f"define_constant: `name` must be a non-empty str, got {name!r}.")
    v = float(value)
    if not math.isfinite(v):
        raise ValueError(f"define_constant: `value` must be finite, got {value!r}.")
    return register_function(_constant(name, v))


def domain_ok(name: str, args, dims):
    """`[..., W]` bool: where function `name`'s arguments are inside its domain."""
    d = DOMAINS.get(name)
    if d is None:
        return jnp.ones_like(args[0] if args else jnp.zeros((1,)), dtype=bool)
    return d(*args, dims)


_BUILTINS: dict[str, Function] = {}


def enable_extended_functions() -> tuple[str, ...]:
    """Registers the richer function set (idempotent); returns `EXTENDED_FUNCTIONS`.

    The thesis's DSL (`+`, `-`, `*`) is what `import jaxabs.pimachine` registers, so that
    thesis-mode programs, error messages and results are unchanged unless the richer set is
    asked for; `pm.regress` and the SR benchmark call this themselves.

    Example:
      >>> pm.enable_extended_functions()
      >>> spec = pm.Spec(actions={"y": 1}, functions=pm.SR_FUNCTIONS)
    """
    if not _BUILTINS:
        _register_builtins()
    for name, fn in _BUILTINS.items():
        if FUNCTIONS.get(name) is not fn:
            register_function(fn)
            if name in _BUILTIN_DOMAINS:
                DOMAINS[name] = _BUILTIN_DOMAINS[name]
    return EXTENDED_FUNCTIONS


def disable_extended_functions() -> None:
    """Removes the richer function set from the registry again (e.g. to isolate tests)."""
    for name, fn in _BUILTINS.items():
        if FUNCTIONS.get(name) is fn:
            del FUNCTIONS[name]
            DOMAINS.pop(name, None)


def unregister_function(name: str) -> None:
    """Removes a user function (registered with `define_function`/`define_constant`)."""
    if name in ("+", "-", "*") or name in _BUILTINS:
        raise ValueError(f"unregister_function: {name!r} is a built-in function.")
    if name not in FUNCTIONS:
        raise ValueError(f"unregister_function: {name!r} is not registered.")
    del FUNCTIONS[name]
    DOMAINS.pop(name, None)


_BUILTIN_DOMAINS: dict[str, Callable] = {}


def _register_builtins():
    _add(Function("mul", 2, _same, lambda a, b, dims: a * b,
              _np_errstate(lambda a, b: a * b), commutative=True))
    _add(Function("/", 2, _broadcast_rule, _div_impl, _div_np))
    _BUILTIN_DOMAINS["/"] = _div_domain
    _add(Function("sin", 1, _unary, lambda x, dims: jnp.sin(x),
              _np_errstate(np.sin)))
    _add(Function("cos", 1, _unary, lambda x, dims: jnp.cos(x),
              _np_errstate(np.cos)))
    _add(Function("exp", 1, _unary, _exp_impl, _np_errstate(np.exp)))
    _BUILTIN_DOMAINS["exp"] = lambda x, dims: x <= EXP_MAX
    _add(Function("log", 1, _unary, _log_impl, _np_errstate(np.log)))
    _BUILTIN_DOMAINS["log"] = lambda x, dims: x > LOG_MIN
    _add(Function("sqrt", 1, _unary, _sqrt_impl, _np_errstate(np.sqrt)))
    _BUILTIN_DOMAINS["sqrt"] = lambda x, dims: x >= 0.0
    _add(Function("square", 1, _unary, lambda x, dims: x * x,
              _np_errstate(lambda x: x * x)))
    _add(Function("cube", 1, _unary, lambda x, dims: x * x * x,
              _np_errstate(lambda x: x * x * x)))
    _add(_constant("pi", math.pi))


EXTENDED_FUNCTIONS = ("mul", "/", "sin", "cos", "exp", "log", "sqrt", "square", "cube", "pi")
# the default function set of symbolic-regression searches (pi is a leaf, not a proposal)
SR_FUNCTIONS = ("+", "-", "*", "/", "sin", "cos", "exp", "log", "sqrt", "square", "cube")
