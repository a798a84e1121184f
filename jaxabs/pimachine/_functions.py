"""Function sets of the DSL as values: `Function`, `FunctionSet` and the built-in sets.

The thesis's DSL uses `+`, `-`, `*` (`THESIS_FUNCTIONS`, the default of `pm.Spec`). The
richer set adds elementwise multiply, protected divide, sin, cos, exp, log, sqrt, square,
cube and the constant pi (`EXTENDED_FUNCTIONS`; `SR_FUNCTIONS` is the set symbolic-regression
searches propose from). A user's own functions are built with `define_function` /
`define_constant` and added to a set with `FunctionSet.extend` or `function_set`:

    sat = pm.define_function("sat", lambda x: jnp.clip(x, -1, 1), 1)
    spec = pm.Spec(actions={"move": 1}, functions=pm.THESIS_FUNCTIONS.extend(sat))

A `FunctionSet` is an immutable, hashable mapping name -> `Function` (iterating it yields the
names, in opcode order); nothing in the package holds a registry, so no call changes what
another call does. Where a set is given as names (`functions=("+", "sin")`), the names are
looked up among the built-ins.

Every built-in is *total*: for every finite input its value and gradient are finite, so
NaN/inf never reach the optimiser, even through the interpreter's unselected branches (the
tape interpreter evaluates every function at every instruction and selects one). Outside its
domain a function returns a protected value (0; the input is first replaced by a safe point,
the "double-where" trick) and the point is *flagged*: `Function.domain` is the domain
predicate the interpreter's validity channel (`pm.domain_mask`, `pm.induce_batched`) uses.

| name | arity | type rule | domain (else protected value 0) |
|---|---|---|---|
| `+`, `-` | 2 | equal dimensions | total |
| `*` | 2 | equal dims, or one side scalar | total |
| `mul` | 2 | equal dimensions, elementwise | total |
| `/` | 2 | like `*` | abs(denominator) > 1e-6 |
| `sin`, `cos`, `square`, `cube` | 1 | dimension-preserving | total |
| `exp` | 1 | dimension-preserving | x <= 30 (value clipped: no float32 overflow) |
| `log` | 1 | dimension-preserving | x > 1e-30 |
| `sqrt` | 1 | dimension-preserving | x >= 0 |
| `pi` | 0 | scalar constant, written `(pi)` | total |

Letters: W padded vector width; `[...]` any leading axes (time steps).

References: thesis sec. 5.3 (the function set F of the DSL is a parameter of the method).
"""

from __future__ import annotations

import dataclasses
import math
import re
import warnings
from collections.abc import Callable, Iterable, Iterator, Mapping

import jax.numpy as jnp
import numpy as np

__all__ = ["Function", "FunctionSet", "function_set", "define_function", "define_constant",
           "enable_extended_functions", "THESIS_FUNCTIONS", "EXTENDED_FUNCTIONS", "SR_FUNCTIONS",
           "BUILTINS", "DIV_EPS", "EXP_MAX", "LOG_MIN"]

DIV_EPS = 1e-6
EXP_MAX = 30.0
LOG_MIN = 1e-30
KEYWORDS = ("do", "let")
NUMBER = re.compile(r"[+-]?(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?")


@dataclasses.dataclass(frozen=True)
class Function:
    """A DSL function: arity, type rule and a JAX implementation on padded vectors.

    Attributes:
      name: the symbol, e.g. `"+"`.
      arity: number of arguments (0, 1 or 2).
      type_rule: `dims (tuple of ints) -> output dim`, raising `ValueError(reason)` when the
        argument dimensions are inconsistent.
      impl: `impl(*args, dims) -> out`, with `args` arrays `[..., W]` zero-padded to a common
        width W and `dims` the (traced) int32 dimensions of the arguments. The output is masked
        to its dimension by the interpreter.
      numpy_impl: the same on unpadded numpy vectors (float64 reference evaluation).
      commutative: argument order does not matter (the search skips mirrored proposals).
      domain: `domain(*args, dims) -> bool [..., W]`, True inside the domain (None: total).
    """

    name: str
    arity: int
    type_rule: Callable[[tuple[int, ...]], int]
    impl: Callable
    numpy_impl: Callable
    commutative: bool = False
    domain: Callable | None = None

    def __post_init__(self):
        if not isinstance(self.name, str) or not self.name:
            raise TypeError(f"Function: `name` must be a non-empty str, got {self.name!r}.")
        if self.name in KEYWORDS or NUMBER.fullmatch(self.name) \
                or re.search(r"[\s()\[\]]", self.name):
            raise ValueError(f"Function: {self.name!r} is not a valid function name.")
        if self.arity not in (0, 1, 2):
            raise ValueError(f"Function: `arity` must be 0, 1 or 2, got {self.arity}.")


class FunctionSet(Mapping):
    """An immutable, hashable set of DSL functions: name -> `Function`, in opcode order.

    Build one with `function_set(...)` or `some_set.extend(...)`; pass it as
    `pm.Spec(functions=...)`, `pm.parse(text, functions=...)` or `pm.execute(...,
    functions=...)`. Equal sets (same functions, same order) hash equally, so compiled
    interpreters are shared by equal sets.
    """

    __slots__ = ("_fns", "_by_name")

    def __init__(self, functions: Iterable[Function] = ()):
        fns = tuple(functions)
        by_name: dict[str, Function] = {}
        for f in fns:
            if not isinstance(f, Function):
                raise TypeError(f"FunctionSet: entries must be pm.Function, got "
                                f"{type(f).__name__}.")
            if f.name in by_name and by_name[f.name] is not f:
                raise ValueError(f"FunctionSet: two different functions are named {f.name!r}.")
            by_name[f.name] = f
        object.__setattr__(self, "_fns", tuple(by_name.values()))
        object.__setattr__(self, "_by_name", by_name)

    def __setattr__(self, name, value):
        raise AttributeError("FunctionSet is immutable; build a new one with `extend`.")

    def __getitem__(self, name: str) -> Function:
        return self._by_name[name]

    def __iter__(self) -> Iterator[str]:
        return iter(self._by_name)

    def __len__(self) -> int:
        return len(self._fns)

    def __hash__(self) -> int:
        return hash(self._fns)

    def __eq__(self, other) -> bool:
        return isinstance(other, FunctionSet) and self._fns == other._fns

    def __repr__(self) -> str:
        return f"pm.function_set({', '.join(map(repr, self))})"

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(self._by_name)

    def extend(self, *items) -> FunctionSet:
        """This set with more functions (built-in names, `Function`s or sets) appended."""
        return function_set(self, *items)

    def only(self, names: Iterable[str]) -> FunctionSet:
        """The sub-set of the given names (in this set's order)."""
        keep = set(names)
        missing = sorted(keep - set(self))
        if missing:
            raise ValueError(f"FunctionSet.only: {missing} are not in {self!r}.")
        return FunctionSet(f for f in self._fns if f.name in keep)


def function_set(*items) -> FunctionSet:
    """A `FunctionSet` from built-in names, `Function`s, and sets (in that order, no repeats).

    Example:
      >>> fs = pm.function_set("+", "*", pm.define_function("softplus", jax.nn.softplus, 1))
    """
    out: list[Function] = []
    for it in items:
        if isinstance(it, FunctionSet):
            out += it.values()
        elif isinstance(it, (list, tuple)):
            out += function_set(*it).values()
        elif isinstance(it, Function):
            out.append(it)
        elif isinstance(it, str):
            if it not in BUILTINS:
                raise ValueError(f"function_set: unknown function {it!r} (built-ins: "
                                 f"{' '.join(BUILTINS)}; build other functions with "
                                 "pm.define_function).")
            out.append(BUILTINS[it])
        else:
            raise TypeError(f"function_set: expected function names, pm.Function or "
                            f"pm.FunctionSet, got {type(it).__name__}.")
    return FunctionSet(out)


def as_function_set(functions, where: str) -> FunctionSet:
    """`functions` (a set, names or Functions) as a FunctionSet; errors name `where`."""
    if isinstance(functions, FunctionSet):
        return functions
    if isinstance(functions, (str, Function)):
        functions = (functions,)
    if isinstance(functions, (bytes, Mapping)) or not isinstance(functions, Iterable):
        raise TypeError(f"{where}: `functions` must be a pm.FunctionSet, a function name or a "
                        f"sequence of names / pm.Function, got {type(functions).__name__}.")
    try:
        return function_set(*functions)
    except (TypeError, ValueError) as e:
        raise type(e)(f"{where}: `functions`: {e}") from None


# ----------------------------------------------------------------------------- type rules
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
    """Broadcasts a scalar side ([..., :1]) against a vector side (padded width W); numpy
    in, numpy out (the host evaluator), else jnp (traced dims)."""
    xp = np if isinstance(a, np.ndarray) and isinstance(b, np.ndarray) else jnp
    a = xp.where(dims[0] == 1, xp.broadcast_to(a[..., :1], a.shape), a)
    b = xp.where(dims[1] == 1, xp.broadcast_to(b[..., :1], b.shape), b)
    return a, b


def _np_errstate(fn):
    def wrapped(*args):
        with np.errstate(all="ignore"):
            return fn(*[np.asarray(a, np.float64) for a in args])
    return wrapped


# ----------------------------------------------------------------------------- constructors
def define_function(name: str, fn: Callable, arity: int, *,
                    type_rule: str | Callable = "same", numpy_fn: Callable | None = None,
                    domain: Callable | None = None, safe_value: float = 1.0,
                    commutative: bool = False) -> Function:
    """A `Function` from a plain elementwise JAX callable (registers nothing).

    The callable works on arrays of any shape (`fn(x)` or `fn(a, b)`); this wraps it into the
    padded-vector form, makes it total (inputs outside `domain` are replaced by `safe_value`
    before the call and the output there is 0, so value and gradient stay finite) and keeps
    `domain` for the validity channel and `pm.domain_report`. Add it to a set to use it:
    `pm.THESIS_FUNCTIONS.extend(f)`.

    Args:
      name: the DSL symbol.
      fn: JAX-traceable elementwise callable of `arity` arrays.
      arity: 1 or 2.
      type_rule: `"same"` (all arguments of one dimension, the output too), `"broadcast"`
        (like `*`: a scalar side broadcasts), or a callable `dims -> out_dim` raising
        `ValueError` on bad dimensions.
      numpy_fn: numpy version for reference checks (default: `fn` on numpy arrays).
      domain: optional elementwise predicate of the same arguments, True inside the domain.
      safe_value: a point inside the domain substituted for out-of-domain inputs.
      commutative: the search skips mirrored argument orders.

    Example:
      >>> softplus = pm.define_function("softplus", jax.nn.softplus, 1)
      >>> pm.parse("(y (softplus (* 2.0 x)))", functions=pm.THESIS_FUNCTIONS.extend(softplus))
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

    def args_of(args):
        *xs, dims = args
        return list(_bcast(xs[0], xs[1], dims)) if arity == 2 else xs

    def impl(*args):
        xs = args_of(args)
        if domain is None:
            return fn(*xs)
        ok = domain(*xs)
        return jnp.where(ok, fn(*[jnp.where(ok, x, safe_value) for x in xs]), 0.0)

    dom = None if domain is None else (lambda *args: domain(*args_of(args)))
    return Function(name, arity, rule, impl,
                    _np_errstate(numpy_fn or (lambda *a: np.asarray(fn(*a)))),
                    commutative=commutative, domain=dom)


def define_constant(name: str, value: float) -> Function:
    """A named scalar constant, written `(name)` in programs (not optimised).

    Example:
      >>> g0 = pm.define_constant("g0", 9.81)
      >>> pm.parse("(y (* (g0) m))", functions=pm.THESIS_FUNCTIONS.extend(g0))
    """
    if not isinstance(name, str) or not name:
        raise TypeError(f"define_constant: `name` must be a non-empty str, got {name!r}.")
    v = float(value)
    if not math.isfinite(v):
        raise ValueError(f"define_constant: `value` must be finite, got {value!r}.")
    return Function(name, 0, _scalar0, lambda a0, dims: jnp.full_like(a0, v),
                    lambda: np.array([v]))


# ----------------------------------------------------------------------------- built-ins
def _scale_impl(a, b, dims):
    a_scalar = dims[0] == 1
    b_scalar = dims[1] == 1
    return jnp.where(a_scalar, a[..., :1] * b, jnp.where(b_scalar, a * b[..., :1], a * b))


def _div_impl(a, b, dims):
    a, b = _bcast(a, b, dims)
    ok = jnp.abs(b) > DIV_EPS
    return jnp.where(ok, a / jnp.where(ok, b, 1.0), 0.0)


def _div_domain(a, b, dims):
    return jnp.abs(_bcast(a, b, dims)[1]) > DIV_EPS


def _div_np(a, b):
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.asarray(a, np.float64) / np.asarray(b, np.float64)


def _protect(fn, lo):
    """`fn` where x > lo, else 0 (finite value and gradient everywhere)."""
    def impl(x, dims):
        ok = x > lo
        return jnp.where(ok, fn(jnp.where(ok, x, 1.0)), 0.0)
    return impl


def _unary_fn(name, impl, np_fn, domain=None):
    return Function(name, 1, _unary, impl, _np_errstate(np_fn), domain=domain)


BUILTINS = FunctionSet([
    Function("+", 2, _same, lambda a, b, dims: a + b, lambda a, b: a + b, commutative=True),
    Function("-", 2, _same, lambda a, b, dims: a - b, lambda a, b: a - b),
    Function("*", 2, _broadcast_rule, _scale_impl, lambda a, b: a * b, commutative=True),
    Function("mul", 2, _same, lambda a, b, dims: a * b, _np_errstate(lambda a, b: a * b),
             commutative=True),
    Function("/", 2, _broadcast_rule, _div_impl, _div_np, domain=_div_domain),
    _unary_fn("sin", lambda x, dims: jnp.sin(x), np.sin),
    _unary_fn("cos", lambda x, dims: jnp.cos(x), np.cos),
    _unary_fn("exp", lambda x, dims: jnp.exp(jnp.minimum(x, EXP_MAX)), np.exp,
              lambda x, dims: x <= EXP_MAX),
    _unary_fn("log", _protect(jnp.log, LOG_MIN), np.log, lambda x, dims: x > LOG_MIN),
    # sqrt(0) = 0 with a finite (zero) gradient
    _unary_fn("sqrt", _protect(jnp.sqrt, 1e-20), np.sqrt, lambda x, dims: x >= 0.0),
    _unary_fn("square", lambda x, dims: x * x, lambda x: x * x),
    _unary_fn("cube", lambda x, dims: x * x * x, lambda x: x * x * x),
    define_constant("pi", math.pi),
])
"""Every built-in function (the names `function_set` resolves)."""

THESIS_FUNCTIONS = BUILTINS.only(("+", "-", "*"))
"""The thesis's DSL, `+`, `-`, `*` (the default of `pm.Spec`)."""

EXTENDED_FUNCTIONS = BUILTINS
"""The thesis's functions and the richer set (mul, /, sin, cos, exp, log, sqrt, square, cube,
pi)."""

SR_FUNCTIONS = BUILTINS.only(("+", "-", "*", "/", "sin", "cos", "exp", "log", "sqrt",
                              "square", "cube"))
"""The default set of symbolic-regression searches (`pm.regress`; pi is a leaf, not a
proposal)."""


def enable_extended_functions() -> FunctionSet:
    """Deprecated, and changes nothing: returns `pm.EXTENDED_FUNCTIONS`.

    Function sets are values now: built-in names (`"sin"`, `"log"`, ...) are always known,
    and a `pm.Spec(functions=...)` says which ones a search may use.
    """
    warnings.warn("pm.enable_extended_functions() is deprecated and changes nothing: every "
                  "built-in function is always available; pass the set you want as "
                  "pm.Spec(functions=pm.SR_FUNCTIONS or pm.EXTENDED_FUNCTIONS).",
                  DeprecationWarning, stacklevel=2)
    return EXTENDED_FUNCTIONS
