"""Canonical forms of programs via sympy: deduplication of algebraically equal candidates.

Two candidate structures are duplicates when they are equal *up to the values of their free
parameters*: `(* p (* x y))`, `(* (* y p) x)` and `(* x (* y (* p q)))` all fit the same
family `c * x * y`. `canonical_key` builds the sympy expression of a structure with one symbol
per parameter (sympy's constructors already sort and combine `Add`/`Mul` terms and powers,
so `(* x x)` and `(square x)` meet), then collapses every parameter-only part of a sum or a
product into one constant `C` (repeated until nothing changes, since merged constants can make
terms combine, `C*x + C*x -> 2*C*x -> C*x`), and returns its `srepr`. Numeric exponents stay
(they are structure: `x**2`, `1/x`); an exact `0` stays distinct from a free constant.

The key is conservative: equal keys are equal families (no false merges of different
families in the fragments the search produces), different keys may still be equal ones
(e.g. `c1*(x + c2)` vs `c1*x + c2` are both affine in x but keep different keys).

Only sympy constructors are called; nothing is parsed or evaluated from text. sympy is an
optional dependency (`pip install "jaxabs[sympy]"`), imported on the first call of `to_sympy` or
`canonical_key`; `fast_key`, which the search uses, needs only the standard library.

References: thesis sec. 5.4.3 (the A* open list; duplicates waste optimisation steps).
"""

from __future__ import annotations

import functools
from fractions import Fraction

from jaxabs.pimachine._dsl import Action, Call, Do, Param, Program, Var

__all__ = ["to_sympy", "canonical_key", "fast_key", "CanonicalCache"]

@functools.cache
def _sympy():
    """The sympy module and its tables, imported on first use (sympy is an optional extra)."""
    try:
        import sympy
    except ModuleNotFoundError as e:
        raise ModuleNotFoundError(
            "jaxabs.pimachine.to_sympy / canonical_key need sympy, an optional dependency: "
            'pip install "jaxabs[sympy]"') from e
    unary = {
        "sin": sympy.sin, "cos": sympy.cos, "exp": sympy.exp, "log": sympy.log,
        "sqrt": sympy.sqrt, "square": lambda a: a ** 2, "cube": lambda a: a ** 3,
    }
    binary = {
        "+": lambda a, b: a + b, "-": lambda a, b: a - b, "*": lambda a, b: a * b,
        "mul": lambda a, b: a * b, "/": lambda a, b: a / b,
    }
    return sympy, sympy.Symbol("C"), unary, binary, {"pi": sympy.pi}


def to_sympy(node, *, symbols: dict | None = None, params: str = "values",
             _counter=None):
    """A sympy expression of an expression / action / per-step program.

    Args:
      node: a `pm.Program` (per-step), `Action` or expression node.
      symbols: optional variable name -> sympy symbol (default: `sympy.Symbol(name)`).
      params: `"values"` (parameters become `sympy.Float`s of their values) or `"symbols"`
        (one symbol `p0, p1, ...` per parameter slot, in preorder; `let` names shared).

    Returns:
      The sympy expression (scalar functions; vector programs are not supported).

    Raises:
      ValueError: for vector parameters or a sequence program.
    """
    sympy, _, _UNARY, _BINARY, _CONSTANTS = _sympy()
    if isinstance(node, Program):
        node = node.root
    if isinstance(node, Do):
        raise ValueError("to_sympy: sequence programs have no single formula.")
    if isinstance(node, Action):
        node = node.arg
    syms = {} if symbols is None else symbols
    counter = [0, {}] if _counter is None else _counter

    def go(n):
        if isinstance(n, Var):
            if n.name not in syms:
                syms[n.name] = sympy.Symbol(n.name)
            return syms[n.name]
        if isinstance(n, Param):
            if n.dim != 1:
                raise ValueError(f"to_sympy: vector parameter {n} is not supported.")
            if params == "values":
                return sympy.Float(n.value[0], 8)
            key = n.name if n.name is not None else id(n)
            if n.name is None or key not in counter[1]:
                counter[1][key] = sympy.Symbol(f"p{counter[0]}")
                counter[0] += 1
            return counter[1][key]
        if isinstance(n, Call):
            args = [go(a) for a in n.args]
            if n.fn in _BINARY:
                return _BINARY[n.fn](*args)
            if n.fn in _UNARY:
                return _UNARY[n.fn](*args)
            if n.fn in _CONSTANTS:
                return _CONSTANTS[n.fn]
            # a user function: an undefined sympy function (a constant: a symbol)
            if not args:
                return sympy.Symbol(f"const_{n.fn}")
            return sympy.Function(f"fn_{_safe(n.fn)}")(*args)
        raise ValueError(f"to_sympy: not an expression: {n!r}.")

    return go(node)


def _safe(name: str) -> str:
    return "".join(ch if ch.isalnum() else f"_{ord(ch)}_" for ch in name)


def _is_const(e) -> bool:
    """Free of variables (only numbers, named constants and collapsed parameters)."""
    c = _sympy()[1]
    return not any(s != c for s in e.free_symbols)


def _has_c(e) -> bool:
    return _sympy()[1] in e.free_symbols


def _collapse(e, param_syms):
    # a group of constants is collapsed to one C only when it holds a free parameter:
    # the numbers of a structure (x - y, x + x = 2x) stay, they are not free
    _C = _sympy()[1]
    if e.is_Symbol:
        return _C if e in param_syms else e
    if e.is_Atom:
        return e
    args = [_collapse(a, param_syms) for a in e.args]
    if e.is_Pow and args[1].is_Number and not _has_c(args[0]):
        return args[0] ** args[1]
    if all(_is_const(a) for a in args):
        return _C if any(_has_c(a) for a in args) else e.func(*args)
    if e.is_Add or e.is_Mul:
        consts = [a for a in args if _is_const(a)]
        others = [a for a in args if not _is_const(a)]
        if any(_has_c(a) for a in consts):
            return e.func(_C, *others)
        return e.func(*args)
    return e.func(*args)


def canonical_key(node) -> str:
    """A string equal for programs that are one family up to parameter values (see module doc).

    Example:
      >>> canonical_key(pm.parse("(y (* 2.0 (* x z)))")) == \
      ...     canonical_key(pm.parse("(y (* (* z -1.0) x))"))
      True
    """
    sympy, _C = _sympy()[:2]
    prefix, _ = _action_prefix(node)
    if isinstance(node, Program):
        node = node.root
    counter = [0, {}]
    e = to_sympy(node, params="symbols", _counter=counter)
    param_syms = set(counter[1].values()) | {_C}
    prev = None
    for _ in range(4):
        e = _collapse(e, param_syms)
        s = sympy.srepr(e)
        if s == prev:
            break
        prev = s
    return prefix + s


class CanonicalCache:
    """Memoises `canonical_key` by the program text's structure (parameter values ignored)."""

    def __init__(self):
        self._memo: dict[str, str] = {}
        self.hits = 0

    def __call__(self, program: Program, structure: str) -> str:
        k = self._memo.get(structure)
        if k is None:
            k = canonical_key(program)
            self._memo[structure] = k
        else:
            self.hits += 1
        return k


# ----------------------------------------------------------------------------- fast keys
# A small simplifier with the same contract as `canonical_key`, ~20x faster (the search
# canonicalises thousands of children per iteration). Normal forms (hashable tuples):
#   ("v", name)                     variable
#   _CONST                          a free constant (parameters and anything made of them)
#   ("n", Fraction)                 a structural number (x/x = 1, x - x = 0)
#   ("+", ((term, coef), ...))      a sum; coef a Fraction, or None for a free coefficient
#   ("*", coef, ((base, exp), ...)) a product of powers with a number or free (None) coef
#   ("f", name, args)               any other function
# Identities used: associativity/commutativity of + and *, x*x = x^2, square/cube as
# powers, a/b = a*b^-1, like terms combine, free constants absorb numbers and signs of the
# same sum/product, a function of constants only is a constant, log(exp(x)) = exp(log(x)) = x.
_CONST = ("C",)
_ONE = Fraction(1)


def _num(v):
    return ("n", Fraction(v))


def _is_num(c):
    return c[0] == "n"


def _split_term(c):
    """A normal form -> (coefficient, monomial key); coefficient None is free."""
    if c[0] == "*":
        coef, facs = c[1], c[2]
        if len(facs) == 1 and facs[0][1] == 1:
            return coef, facs[0][0]
        return coef, ("*", _ONE, facs)
    return _ONE, c


def _mulc(a, b):
    return None if a is None or b is None else a * b


def _sum(items):
    terms: dict = {}
    free_const = False
    num = Fraction(0)
    for sign, c in items:
        if c == _CONST:
            free_const = True
            continue
        if _is_num(c):
            num += sign * c[1]
            continue
        parts = c[1] if c[0] == "+" else ((c, _ONE),)
        for t, coef in parts:
            if t == _CONST:
                free_const = True
                continue
            k2, mono = _split_term(t)
            coef = _mulc(_mulc(coef, k2), Fraction(sign))
            if mono in terms:
                old = terms[mono]
                terms[mono] = None if (old is None or coef is None) else old + coef
            else:
                terms[mono] = coef
    terms = {m: k for m, k in terms.items() if k is None or k != 0}
    if free_const:
        terms[_CONST] = _ONE
    elif num != 0:
        terms[("n", _ONE)] = num
    if not terms:
        return _num(0)
    if len(terms) == 1:
        (m, k), = terms.items()
        if m == _CONST:
            return _CONST
        if m == ("n", _ONE):
            return _num(k)
        return _prod([(m, 1)], coef=k)
    return ("+", tuple(sorted(terms.items(), key=repr)))


def _prod(items, coef=_ONE):
    facs: dict = {}
    for c, e in items:
        if c == _CONST:
            coef = None
            continue
        if _is_num(c):
            if c[1] == 0:
                return _num(0) if e > 0 else _CONST  # protected x/0: a constant
            if coef is not None:
                coef = coef * c[1] ** e if (e > 0 or c[1] != 0) else coef
            continue
        if c[0] == "*":
            k = c[1]
            coef = None if (coef is None or k is None) else coef * k ** e
            for b, x in c[2]:
                facs[b] = facs.get(b, 0) + x * e
            continue
        if c[0] == "+":
            lead = c[1][0][1]
            if lead is not None and lead < 0:  # sign-normalise a sum factor
                c = ("+", tuple(sorted(((m, None if k is None else -k) for m, k in c[1]),
                                       key=repr)))
                if coef is not None and e % 2:
                    coef = -coef
        facs[c] = facs.get(c, 0) + e
    facs = {b: x for b, x in facs.items() if x != 0}
    if not facs:
        return _CONST if coef is None else _num(coef)
    if coef is not None and coef == 0:
        return _num(0)
    if len(facs) == 1 and coef == 1:
        (b, x), = facs.items()
        if x == 1:
            return b
    return ("*", coef, tuple(sorted(facs.items(), key=repr)))


def _canon(n):
    if isinstance(n, Var):
        return ("v", n.name)
    if isinstance(n, Param):
        if n.dim != 1:
            return ("p", n.dim) if n.name is None else ("pn", n.name)
        return _CONST
    if not isinstance(n, Call):
        raise ValueError(f"fast_key: not an expression: {n!r}.")
    args = [_canon(a) for a in n.args]
    f = n.fn
    if f == "+":
        return _sum([(1, args[0]), (1, args[1])])
    if f == "-":
        return _sum([(1, args[0]), (-1, args[1])])
    if f in ("*", "mul"):
        return _prod([(args[0], 1), (args[1], 1)])
    if f == "/":
        return _prod([(args[0], 1), (args[1], -1)])
    if f == "square":
        return _prod([(args[0], 2)])
    if f == "cube":
        return _prod([(args[0], 3)])
    if f in ("log", "exp") and args[0][0] == "f" and args[0][1] == ("exp" if f == "log"
                                                                   else "log"):
        return args[0][2][0]  # log(exp(x)) = x; exp(log(x)) = x on log's domain
    if args and all(a == _CONST or _is_num(a) for a in args):
        if any(a == _CONST for a in args):
            return _CONST
    return ("f", f, tuple(args))


def fast_key(node) -> str:
    """Like `canonical_key` (equal keys: one family up to parameter values), without sympy.

    Example:
      >>> fast_key(pm.parse("(y (* x x))")) == fast_key(pm.parse("(y (square x))"))
      True
    """
    prefix, node = _action_prefix(node)
    return prefix + repr(_canon(node))


def _action_prefix(node) -> tuple[str, object]:
    """`("<action>:", its argument)` for a Program or Action, else `("", node)`."""
    if isinstance(node, Program):
        node = node.root
    if isinstance(node, Action):
        return node.name + ":", node.arg
    return "", node
