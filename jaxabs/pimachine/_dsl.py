"""The pi-machine's LISP-like DSL: ASTs, the function registry, parser, printer, type checker.

A program is a primitive action applied to an expression, `(accel (+ (* -4.0 x) (* -0.3 v)))`
(per-step mode: called at every time step), or a sequence of actions,
`(do (pick cube-5-loc) (place (+ cube-4-loc [-0.05 1.17])))` (sequence mode: statement k
reads memory at step k). Expressions are function calls, memory variables (symbols) and free
parameters (numbers `-4.0` or vectors `[a b]`). A parameter shared by several statements is
bound with `let`: `(let [p [-0.05 1.17]] (do ... (place (+ cube-4-loc p)) ...))`.

Parsing never evaluates code: the text is tokenised and turned into frozen dataclasses.
Parameter values are stored as float32-representable Python floats, so `parse(str(p)) == p`.

References: thesis sec. 5.3 (programs as maps from variables and parameters to actions) and
Fig. 43 (the `let`-bound relation parameter).
"""

from __future__ import annotations

import dataclasses
import re
from collections.abc import Iterator, Mapping, Sequence

import numpy as np

from jaxabs._validate import MAX_MESSAGE, check_array, check_name, fail
from jaxabs.pimachine._functions import BUILTINS, KEYWORDS, FunctionSet, as_function_set
from jaxabs.pimachine._functions import NUMBER as _NUMBER

__all__ = ["Var", "Param", "Call", "Action", "Do", "Program", "parse", "ParseError",
           "ProgramTypeError", "Node", "MAX_DEPTH", "MAX_TEXT", "check_symbol"]

MAX_DEPTH = 100
"""The deepest nesting a program may have: brackets in `parse`, nodes in a constructed tree.

`parse` raises `ParseError` on text nested deeper; `Call`, `Action` and `Do` raise
`ValueError` when built deeper. Every tree walk (printing, `==`, `hash`, depth,
complexity, execution) is therefore bounded far below Python's recursion limit.
"""

MAX_TEXT = 100_000
"""The longest program text `parse` reads, in characters (longer is a `ParseError`)."""

_SYMBOL_RX = re.compile(r"(?!" + _NUMBER.pattern + r"\Z)[^\s()\[\]]+")


def check_symbol(where: str, name: str, value, *, reserved=()) -> str:
    """A name that `str(program)` prints and `parse` reads back: a printable token without
    whitespace or brackets that is not a number, a keyword (`do`, `let`) or in `reserved`."""
    if isinstance(value, str) and value and value.isprintable() and len(value) <= 64 \
            and not _SYMBOL_RX.fullmatch(value):
        fail(where, name, "a symbol that prints and parses back (no whitespace or brackets, "
             "not a number)", value)
    return check_name(where, name, value, reserved=(*KEYWORDS, *reserved), pattern=_SYMBOL_RX)


def _nest(node) -> int:
    return getattr(node, "_nest", 0)


def _set_nest(node, children) -> None:
    n = 1 + max((_nest(c) for c in children), default=0)
    if n > MAX_DEPTH:
        raise ValueError(f"{type(node).__name__}: the program is nested {n} levels deep, more "
                         f"than pm.MAX_DEPTH = {MAX_DEPTH}.")
    object.__setattr__(node, "_nest", n)


# ----------------------------------------------------------------------------- AST
def _f32(v: float) -> float:
    with np.errstate(over="ignore"):  # out of float32 range -> inf, refused by the caller
        return float(np.float32(v))


def _fmt_num(v: float) -> str:
    s = str(np.float32(v))
    if s in ("nan", "inf", "-inf"):
        raise ValueError(f"parameter value {v} is not finite.")
    return s


@dataclasses.dataclass(frozen=True)
class Var:
    """A memory variable (state symbol), read at the current time step."""

    name: str

    def __post_init__(self):
        if not (type(self.name) is str and _SYMBOL_RX.fullmatch(self.name)
                and self.name.isprintable() and self.name not in KEYWORDS):
            check_symbol("pm.Var", "name", self.name)

    def __str__(self) -> str:
        return self.name


@dataclasses.dataclass(frozen=True)
class Param:
    """A free parameter: a scalar (`len(value) == 1`) or a vector.

    `name` is set for parameters bound by `let` (shared by all nodes with that name).
    """

    value: tuple[float, ...]
    name: str | None = None

    def __post_init__(self):
        value = self.value
        if not (type(value) is tuple and all(type(v) is float for v in value)):
            value = check_array("pm.Param", "value", value, ndim=(0, 1), kind="number",
                                finite=False)  # no str, bool or complex; finiteness below
        if self.name is not None:
            check_symbol("pm.Param", "name", self.name)
        vals = tuple(_f32(v) for v in np.ravel(np.asarray(value, dtype=np.float64)))
        if not vals:
            raise ValueError("a parameter needs at least one value.")
        if not all(np.isfinite(vals)):
            fail("pm.Param", "value", "finite in float32 (no NaN or inf)", vals)
        object.__setattr__(self, "value", vals)

    @property
    def dim(self) -> int:
        return len(self.value)

    def literal(self) -> str:
        if self.dim == 1:
            return _fmt_num(self.value[0])
        return "[" + " ".join(_fmt_num(v) for v in self.value) + "]"

    def __str__(self) -> str:
        return self.name if self.name is not None else self.literal()


@dataclasses.dataclass(frozen=True)
class Call:
    """A function call `(fn arg ...)`; `fn` names a registered `Function`."""

    fn: str
    args: tuple[Node, ...]

    def __post_init__(self):
        if type(self.fn) is not str or not self.fn:
            fail("pm.Call", "fn", "a function name (a non-empty str)", self.fn, exc=TypeError)
        if type(self.args) is not tuple:
            if not isinstance(self.args, (tuple, list)):
                fail("pm.Call", "args", "a tuple of expressions", self.args, exc=TypeError)
            object.__setattr__(self, "args", tuple(self.args))
        for i, a in enumerate(self.args):
            if not isinstance(a, (Var, Param, Call)):
                fail("pm.Call", f"args[{i}]", "an expression (pm.Var, pm.Param or pm.Call)", a,
                     exc=TypeError)
        _set_nest(self, self.args)
        object.__setattr__(self, "_depth", 1 + max(
            (getattr(a, "_depth", 0) for a in self.args), default=-1))  # (pi): depth 0

    def __str__(self) -> str:
        return "(" + " ".join([self.fn, *map(str, self.args)]) + ")"


@dataclasses.dataclass(frozen=True)
class Action:
    """A primitive action with its parameter expression, `(accel expr)`."""

    name: str
    arg: Node

    def __post_init__(self):
        if not (type(self.name) is str and _SYMBOL_RX.fullmatch(self.name)
                and self.name.isprintable() and self.name not in KEYWORDS):
            check_symbol("pm.Action", "name", self.name)
        if not isinstance(self.arg, (Var, Param, Call)):
            fail("pm.Action", "arg", "an expression (pm.Var, pm.Param or pm.Call)", self.arg,
                 exc=TypeError)
        _set_nest(self, (self.arg,))

    def __str__(self) -> str:
        return f"({self.name} {self.arg})"


@dataclasses.dataclass(frozen=True)
class Do:
    """A sequence of actions `(do a1 a2 ...)`; statement k reads memory at step k."""

    body: tuple[Action, ...]

    def __post_init__(self):
        if not isinstance(self.body, (tuple, list)) or not all(
                isinstance(a, Action) for a in self.body):
            fail("pm.Do", "body", "a tuple of pm.Action statements", self.body, exc=TypeError)
        object.__setattr__(self, "body", tuple(self.body))
        _set_nest(self, self.body)

    def __str__(self) -> str:
        return "(" + " ".join(["do", *map(str, self.body)]) + ")"


Node = Var | Param | Call


def iter_nodes(node) -> Iterator:
    """All nodes of an expression/action/sequence, parents before children (preorder)."""
    stack = [node]
    while stack:
        n = stack.pop()
        yield n
        if isinstance(n, Call):
            stack.extend(reversed(n.args))
        elif isinstance(n, Action):
            stack.append(n.arg)
        elif isinstance(n, Do):
            stack.extend(reversed(n.body))


def replace_at(node, path, new):
    """`node` with the subtree at `path` (argument indices from `node`) replaced by `new`."""
    if not path:
        return new
    args = list(node.args)
    args[path[0]] = replace_at(args[path[0]], path[1:], new)
    return Call(node.fn, tuple(args))


def expr_depth(node) -> int:
    """Depth of an expression: a leaf is 0, a call is 1 + its deepest argument."""
    return getattr(node, "_depth", 0) if isinstance(node, Call) else 0


# ----------------------------------------------------------------------------- tokenizer
_TOKEN = re.compile(r"\s*(?:(?P<open>[(\[])|(?P<close>[)\]])|(?P<atom>[^\s()\[\]]+))")


_WINDOW = 100  # a longer line is shown this many characters either side of the error


class ParseError(ValueError):
    """A syntax error, with the position and a caret under the offending text."""

    def __init__(self, msg: str, text: str, pos: int):
        line_start = text.rfind("\n", 0, pos) + 1
        line_end = text.find("\n", pos)
        line_end = line_end if line_end >= 0 else len(text)
        self.line = text.count("\n", 0, pos) + 1  # 1-based
        self.column = pos - line_start + 1  # 1-based
        if line_end - line_start <= 2 * _WINDOW:  # the whole line, caret under the column
            lo, hi = line_start, line_end
        else:  # a window of a long line
            lo, hi = max(line_start, pos - _WINDOW), min(line_end, pos + _WINDOW)
        shown = ("..." if lo > line_start else "") + text[lo:hi] + (
            "..." if hi < line_end else "")
        caret = pos - lo + (3 if lo > line_start else 0)
        keep = MAX_MESSAGE - 2 * _WINDOW - 70  # room for the position, the line and the caret
        if len(msg) > keep:
            msg = msg[:keep // 2 - 3] + " ... " + msg[-(keep // 2 - 3):]
        super().__init__(f"{msg} at line {self.line}, column {self.column} (position {pos}):"
                         f"\n  {shown}\n  {' ' * caret}^")
        self.pos = pos


class ProgramTypeError(TypeError):
    """A dimension/typing error naming the offending sub-expression."""

    def __init__(self, msg: str, node=None):
        where = f" in `{node}`" if node is not None else ""
        text = f"{msg}{where}"
        if len(text) > MAX_MESSAGE:
            text = text[:MAX_MESSAGE // 2 - 3] + " ... " + text[-(MAX_MESSAGE // 2 - 3):]
        super().__init__(text)
        self.node = node


def _tokenize(text: str):
    toks, pos, depth = [], 0, 0
    text_len = len(text)
    if text_len > MAX_TEXT:
        raise ParseError(f"the program text has {text_len} characters, more than pm.MAX_TEXT = "
                         f"{MAX_TEXT}", text, MAX_TEXT)
    while pos < text_len:
        m = _TOKEN.match(text, pos)
        if m is None:
            if text[pos:].strip() == "":
                break
            raise ParseError("unexpected character", text, pos)
        if m.group("atom") and not m.group("atom").isprintable():
            raise ParseError(f"symbol {m.group('atom')!r} is not printable", text,
                             m.start("atom"))
        if m.group("open"):
            depth += 1
            if depth > MAX_DEPTH:
                raise ParseError(f"the program is nested more than pm.MAX_DEPTH = {MAX_DEPTH} "
                                 "brackets deep", text, m.start("open"))
            toks.append((m.group("open"), m.start("open")))
        elif m.group("close"):
            depth -= 1
            toks.append((m.group("close"), m.start("close")))
        elif m.group("atom"):
            toks.append((m.group("atom"), m.start("atom")))
        pos = m.end()
    return toks


# ----------------------------------------------------------------------------- parser
class _Parser:
    def __init__(self, text: str, functions: FunctionSet):
        self.text = text
        self.functions = functions
        self.toks = _tokenize(text)
        self.i = 0

    def _peek(self):
        return self.toks[self.i] if self.i < len(self.toks) else (None, len(self.text))

    def _next(self):
        tok = self._peek()
        if tok[0] is None:
            raise ParseError("unexpected end of input", self.text, len(self.text))
        self.i += 1
        return tok

    def _expect(self, what: str):
        tok, pos = self._next()
        if tok != what:
            raise ParseError(f"expected {what!r}, found {tok!r}", self.text, pos)

    def program(self) -> Program:
        tok, pos = self._peek()
        if tok is None:
            raise ParseError("empty program", self.text, 0)
        root = self._top({})
        tok, pos = self._peek()
        if tok is not None:
            raise ParseError(f"unexpected {tok!r} after the end of the program", self.text, pos)
        return Program(root)

    def _top(self, env):
        tok, pos = self._next()
        if tok != "(":
            raise ParseError("a program must be an action `(name expr)`, `(do ...)` or "
                             f"`(let [...] ...)`, found {tok!r}", self.text, pos)
        head, hpos = self._next()
        if head == "let":
            self._expect("[")
            new_env = dict(env)
            while True:
                tok, tpos = self._next()
                if tok == "]":
                    break
                if tok in ("(", "[", ")") or _NUMBER.fullmatch(tok) or tok in KEYWORDS:
                    raise ParseError(f"`let` binds symbols to numbers, found {tok!r}",
                                     self.text, tpos)
                vpos = self._peek()[1]
                value = self._literal()
                if value is None:
                    raise ParseError(f"`let` binding of {tok!r} needs a number or a vector "
                                     "literal", self.text, vpos)
                new_env[tok] = Param(value, name=tok)
            body = self._top(new_env)
            self._expect(")")
            return body
        if head == "do":
            stmts = []
            while self._peek()[0] != ")":
                if self._peek()[0] is None:
                    raise ParseError("unclosed `(do`", self.text, hpos)
                stmt = self._top(env)
                if not isinstance(stmt, Action):
                    raise ParseError("`do` statements must be actions", self.text, hpos)
                stmts.append(stmt)
            self._expect(")")
            return Do(tuple(stmts))
        return self._action(head, hpos, env)

    def _args(self, head, hpos, env):
        """Parses expressions up to and including the `)` closing `(head ...`."""
        args = []
        while self._peek()[0] != ")":
            if self._peek()[0] is None:
                raise ParseError(f"unclosed `({head}`", self.text, hpos)
            args.append(self._expr(env))
        self._next()
        return args

    def _action(self, head, hpos, env):
        if head in ("(", "[", ")", "]") or _NUMBER.fullmatch(head) or head in self.functions:
            raise ParseError(f"expected an action name, found {head!r}", self.text, hpos)
        args = self._args(head, hpos, env)
        if len(args) != 1:
            raise ParseError(f"action `{head}` takes one argument (its parameter vector), got "
                             f"{len(args)}", self.text, hpos)
        return Action(head, args[0])

    def _check_finite(self, tok, pos):
        with np.errstate(over="ignore"):
            if not np.isfinite(np.float32(float(tok))):
                raise ParseError(f"number {tok!r} is out of float32 range", self.text, pos)

    def _literal(self):
        tok, pos = self._peek()
        if tok is not None and _NUMBER.fullmatch(tok):
            self.i += 1
            self._check_finite(tok, pos)
            return (float(tok),)
        if tok == "[":
            self.i += 1
            vals = []
            while True:
                t, p = self._next()
                if t == "]":
                    break
                if not _NUMBER.fullmatch(t):
                    raise ParseError(f"vector literals hold numbers only, found {t!r}",
                                     self.text, p)
                self._check_finite(t, p)
                vals.append(float(t))
            if not vals:
                raise ParseError("empty vector literal", self.text, pos)
            return tuple(vals)
        return None

    def _expr(self, env):
        tok, pos = self._peek()
        lit = self._literal()
        if lit is not None:
            return Param(lit)
        tok, pos = self._next()
        if tok == "(":
            head, hpos = self._next()
            if head not in self.functions:
                if head in KEYWORDS:
                    raise ParseError(f"`{head}` is only allowed at the top of a program",
                                     self.text, hpos)
                raise ParseError(f"unknown function {head!r} (known: "
                                 f"{' '.join(sorted(self.functions))})", self.text, hpos)
            fn = self.functions[head]
            args = self._args(head, hpos, env)
            if len(args) != fn.arity:
                raise ParseError(f"function `{head}` takes {fn.arity} arguments, got "
                                 f"{len(args)}", self.text, hpos)
            return Call(head, tuple(args))
        if tok in (")", "]"):
            raise ParseError(f"unexpected {tok!r}", self.text, pos)
        if tok in KEYWORDS:
            raise ParseError(f"{tok!r} cannot be used as a value", self.text, pos)
        if tok in env:
            return env[tok]
        return Var(tok)


def parse(text: str, *, functions=None) -> Program:
    """Parses an S-expression program; never evaluates anything.

    A symbol in call position, `(log x)`, names a function of `functions`; a bare symbol is
    a memory variable (also one named like a function: `(y (+ log x))` reads variable `log`).

    Args:
      text: e.g. `"(accel (+ (* -4.0 x) (* -0.3 v)))"` or
        `"(do (pick cube-5-loc) (place (+ cube-4-loc [-0.05 1.17])))"`.
      functions: the functions calls may name (a `pm.FunctionSet` or names; default: every
        built-in, `pm.EXTENDED_FUNCTIONS`).

    Returns:
      A `Program`; `str(program)` prints it back (canonical spacing and numbers).

    Raises:
      ParseError (a ValueError) with the position of the offending token; also for text
        longer than `pm.MAX_TEXT` characters or nested deeper than `pm.MAX_DEPTH` brackets.

    Example:
      >>> str(parse("(accel (* -4.0 x))"))
      '(accel (* -4.0 x))'
    """
    if not isinstance(text, str):
        raise TypeError(f"parse: `text` must be a str, got {type(text).__name__}.")
    fs = BUILTINS if functions is None else as_function_set(functions, "parse")
    return _Parser(text, fs).program()


# ----------------------------------------------------------------------------- Program
@dataclasses.dataclass(frozen=True)
class Program:
    """A pi-machine program: an `Action` (per-step mode) or a `Do` sequence.

    Attributes:
      root: the `Action` or `Do` node. Parameters with the same `name` are one shared slot.
    """

    root: Action | Do

    def __post_init__(self):
        if not isinstance(self.root, (Action, Do)):
            raise TypeError(f"Program: `root` must be an Action or Do, got {type(self.root)}.")
        shared: dict[str, tuple[float, ...]] = {}
        for n in iter_nodes(self.root):
            if isinstance(n, Param) and n.name is not None:
                if shared.setdefault(n.name, n.value) != n.value:
                    raise ValueError(f"Program: shared parameter {n.name!r} has two values.")

    # -- printing
    def __str__(self) -> str:
        names = []
        for n in iter_nodes(self.root):
            if isinstance(n, Param) and n.name is not None and n not in names:
                names.append(n)
        if not names:
            return str(self.root)
        binds = " ".join(f"{p.name} {p.literal()}" for p in names)
        return f"(let [{binds}] {self.root})"

    def __repr__(self) -> str:
        return f"pm.parse({str(self)!r})"

    @staticmethod
    def parse(text: str, *, functions=None) -> Program:
        return parse(text, functions=functions)

    # -- structure
    @property
    def mode(self) -> str:
        return "sequence" if isinstance(self.root, Do) else "per_step"

    @property
    def statements(self) -> tuple[Action, ...]:
        return self.root.body if isinstance(self.root, Do) else (self.root,)

    def params(self) -> list[Param]:
        """Parameter slots in preorder: each unnamed occurrence, each `let` name once."""
        out, names = [], set()
        for n in iter_nodes(self.root):
            if isinstance(n, Param):
                if n.name is None:
                    out.append(n)
                elif n.name not in names:
                    names.add(n.name)
                    out.append(n)
        return out

    @property
    def num_params(self) -> int:
        return len(self.params())

    @property
    def num_variables(self) -> int:
        return sum(1 for n in iter_nodes(self.root) if isinstance(n, Var))

    @property
    def depth(self) -> int:
        return max((expr_depth(s.arg) for s in self.statements), default=0)

    @property
    def size(self) -> int:
        """Number of expression nodes (calls, variables, parameters)."""
        return sum(1 for n in iter_nodes(self.root) if isinstance(n, (Var, Param, Call)))

    def complexity(self, weights: Sequence[float] = (10.0, 5.0, 1.0)) -> float:
        """C(rho) = w0 * depth + w1 * #params + w2 * #variables (thesis sec. 5.4.3.1)."""
        w = tuple(weights)
        return float(w[0] * self.depth + w[1] * self.num_params + w[2] * self.num_variables)

    def variables(self) -> list[str]:
        return sorted({n.name for n in iter_nodes(self.root) if isinstance(n, Var)})

    def rounded(self, sig: int = 3) -> Program:
        """The same program with every parameter rounded to `sig` significant figures."""
        def r(v):
            return float(f"{v:.{sig}g}")

        def go(n):
            if isinstance(n, Param):
                return Param(tuple(r(v) for v in n.value), n.name)
            if isinstance(n, Call):
                return Call(n.fn, tuple(go(a) for a in n.args))
            if isinstance(n, Action):
                return Action(n.name, go(n.arg))
            if isinstance(n, Do):
                return Do(tuple(go(s) for s in n.body))
            return n

        return Program(go(self.root))

    # -- typing
    def check(self, variables: Mapping[str, int], actions: Mapping[str, int],
              functions=None) -> None:
        """Type-checks dimensions against memory variables and actions.

        Args:
          variables: variable name -> dimension.
          actions: action name -> parameter dimension.
          functions: the allowed functions (a `pm.FunctionSet` or names; default: every
            built-in).

        Raises:
          ProgramTypeError (a TypeError) naming the offending sub-expression.
        """
        allowed = BUILTINS if functions is None else as_function_set(functions, "check")
        for stmt in self.statements:
            if stmt.name not in actions:
                raise ProgramTypeError(
                    f"unknown action `{stmt.name}` (known: {', '.join(sorted(actions))})", stmt)
            d = expr_dim(stmt.arg, variables, allowed)
            if d != actions[stmt.name]:
                raise ProgramTypeError(
                    f"action `{stmt.name}` takes a parameter of dimension {actions[stmt.name]},"
                    f" but its argument `{stmt.arg}` has dimension {d}", stmt)


def expr_dim(node, variables: Mapping[str, int], allowed: FunctionSet) -> int:
    """The dimension of an expression (raises ProgramTypeError on inconsistency)."""
    if not isinstance(allowed, FunctionSet):
        allowed = as_function_set(allowed, "expr_dim")
    if isinstance(node, Param):
        return node.dim
    if isinstance(node, Var):
        if node.name not in variables:
            raise ProgramTypeError(
                f"unknown variable `{node.name}` (memory holds: "
                f"{', '.join(sorted(variables))})", node)
        return int(variables[node.name])
    if isinstance(node, Call):
        if node.fn not in allowed:
            raise ProgramTypeError(
                f"function `{node.fn}` is not allowed (not in the function set)", node)
        dims = tuple(expr_dim(a, variables, allowed) for a in node.args)
        try:
            return int(allowed[node.fn].type_rule(dims))
        except ValueError as e:
            desc = ", ".join(f"`{a}` has dimension {d}"
                             for a, d in zip(node.args, dims, strict=True))
            raise ProgramTypeError(f"`{node.fn}` {e}: {desc}", node) from None
    raise ProgramTypeError(f"not an expression: {node!r}")
