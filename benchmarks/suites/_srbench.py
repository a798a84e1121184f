"""Ground-truth symbolic-regression problems (SRBench's Feynman and Strogatz sets), generated here.

- `parse_formula(text, variables)`: a small recursive-descent parser for infix formulas (the
  Feynman CSV, peers' model strings) that builds sympy expressions from an explicit whitelist
  of names and functions. It never calls `eval`, `exec`, `sympify` or `parse_expr`: an
  unknown name or character is a `ValueError`.
- `sympy_numeric(expr, data)`: float64 evaluation of a sympy expression by walking its tree
  (no code generation, no `lambdify`).
- `FEYNMAN_15`, `feynman_problems(csv)`, `feynman_data(problem, n, rng)`: the 15 AI Feynman
  equations SRBench methods solve most often, with the variable ranges of the CSV.
- `STROGATZ`, `strogatz_data(system, rng)`: the 7 two-dimensional ODE systems (14 targets) of
  SRBench's Strogatz set, integrated with scipy from 4 initial conditions each; the targets
  are the true derivatives at the visited states.
- `judge(model, truth, ranges)` / `exact_recovery(...)`: SRBench's symbolic-solution rule:
  with symbols positive where their ranges are and every constant rounded to 3 significant
  figures and made rational, the difference model - truth or the ratio model / truth is a
  constant (checked on 200 random points in float64, then confirmed with `sympy.simplify`
  when the expression is small).

References: La Cava et al., "Contemporary symbolic regression methods and their relative
performance", NeurIPS Datasets & Benchmarks 2021 (SRBench); Udrescu & Tegmark 2020 (AI
Feynman); Strogatz, "Nonlinear dynamics and chaos" (the ODE systems).
"""

from __future__ import annotations

import contextlib
import csv
import dataclasses
import math
import re
import signal
import threading
from collections.abc import Mapping, Sequence

import numpy as np
import sympy

__all__ = ["parse_formula", "sympy_numeric", "round_floats", "exact_recovery", "model_size",
           "r2_score", "judge", "FEYNMAN_15", "FeynmanProblem", "feynman_problems", "feynman_data",
           "STROGATZ", "StrogatzSystem", "strogatz_data", "FORMULA_FUNCTIONS"]

FORMULA_FUNCTIONS = {
    "sin": sympy.sin, "cos": sympy.cos, "tan": sympy.tan, "exp": sympy.exp,
    "log": sympy.log, "ln": sympy.log, "sqrt": sympy.sqrt, "tanh": sympy.tanh,
    "asin": sympy.asin,
    "arcsin": sympy.asin, "acos": sympy.acos, "arccos": sympy.acos, "atan": sympy.atan,
    "arctan": sympy.atan, "abs": sympy.Abs, "square": lambda a: a ** 2,
    "cube": lambda a: a ** 3, "cot": sympy.cot,
    # gplearn's prefix operators
    "add": lambda a, b: a + b, "sub": lambda a, b: a - b, "mul": lambda a, b: a * b,
    "div": lambda a, b: a / b, "neg": lambda a: -a, "inv": lambda a: 1 / a,
}
_CONST = {"pi": sympy.pi}
MAX_FORMULA = 10_000  # characters of a formula
MAX_NESTING = 100  # nested brackets, function calls, unary signs and exponents
MAX_EXPONENT = 1000  # |exponent| of a numeric power
MAX_DIGITS = 10_000  # decimal digits of an exact number a power may build


def _short(text: str, limit: int = 80) -> str:
    r = repr(text)
    return r if len(r) <= limit else r[:limit - 3] + "..."


def _numeric_digits(x) -> float:
    """Decimal digits of an exact rational's numerator and denominator (0 otherwise)."""
    if not x.is_Rational:
        return 0.0
    return 0.30103 * max(abs(int(x.p)).bit_length(), abs(int(x.q)).bit_length())
_TOK = re.compile(r"\s*(?:(?P<num>(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?)|(?P<name>[A-Za-z_]"
                  r"[A-Za-z_0-9]*)|(?P<op>\*\*|[-+*/^(),]))")


def _tokens(text: str):
    pos, out = 0, []
    text = text.strip()
    while pos < len(text):
        m = _TOK.match(text, pos)
        if m is None or m.end() == pos:
            raise ValueError(f"parse_formula: unexpected character {text[pos]!r} at {pos} in "
                             f"{_short(text)}.")
        kind = m.lastgroup
        out.append((kind, m.group(kind)))
        pos = m.end()
    return out


class _FormulaParser:
    """expr := term (('+'|'-') term)*; term := unary (('*'|'/') unary)*;
    unary := ('-'|'+') unary | power; power := atom (('**'|'^') unary)?;
    atom := number | name | name '(' expr (',' expr)* ')' | '(' expr ')'."""

    def __init__(self, text, symbols, functions):
        if len(text) > MAX_FORMULA:
            raise ValueError(f"parse_formula: `text` must have at most {MAX_FORMULA} "
                             f"characters, got {len(text)}.")
        self.text, self.toks, self.i, self.symbols = _short(text), _tokens(text), 0, symbols
        self.functions, self.depth = functions, 0

    def peek(self):
        return self.toks[self.i] if self.i < len(self.toks) else (None, None)

    def take(self, value=None):
        tok = self.peek()
        if tok[0] is None or (value is not None and tok[1] != value):
            raise ValueError(f"parse_formula: expected {value or 'more input'!r} in "
                             f"{self.text}.")
        self.i += 1
        return tok

    def parse(self):
        e = self.expr()
        if self.peek()[0] is not None:
            raise ValueError(f"parse_formula: unexpected {self.peek()[1]!r} in {self.text}.")
        return e

    def expr(self):
        e = self.term()
        while self.peek()[1] in ("+", "-"):
            op = self.take()[1]
            t = self.term()
            e = e + t if op == "+" else e - t
        return e

    def term(self):
        e = self.unary()
        while self.peek()[1] in ("*", "/"):
            op = self.take()[1]
            u = self.unary()
            e = e * u if op == "*" else e / u
        return e

    def unary(self):
        # every recursion of the grammar passes here: bound it
        self.depth += 1
        if self.depth > MAX_NESTING:
            raise ValueError(f"parse_formula: `text` is nested more than {MAX_NESTING} levels "
                             f"deep (brackets, calls, signs, exponents) in {self.text}.")
        try:
            if self.peek()[1] in ("-", "+"):
                op = self.take()[1]
                u = self.unary()
                return -u if op == "-" else u
            return self.power()
        finally:
            self.depth -= 1

    def power(self):
        base = self.atom()
        if self.peek()[1] in ("**", "^"):
            self.take()
            ex = self.unary()
            self._check_power(base, ex)
            return base ** ex
        return base

    def _check_power(self, base, ex):
        """Refuses exponent bombs (`9**9**9**9`) before sympy evaluates them exactly."""
        if ex.is_Number:
            if abs(float(ex)) > MAX_EXPONENT:
                raise ValueError(f"parse_formula: exponents must be at most {MAX_EXPONENT} in "
                                 f"magnitude, got {_short(str(ex))} in {self.text}.")
            if base.is_Rational and ex.is_Rational and \
                    _numeric_digits(base) * abs(float(ex)) > MAX_DIGITS:
                raise ValueError(f"parse_formula: the power {_short(str(base))}**"
                                 f"{_short(str(ex))} would have more than {MAX_DIGITS} digits "
                                 f"in {self.text}.")

    def atom(self):
        kind, val = self.take()
        if kind == "num":
            if re.fullmatch(r"\d+", val):
                return sympy.Integer(int(val))
            return sympy.Float(val, 15)
        if kind == "name":
            if self.peek()[1] == "(":
                if val not in self.functions:
                    raise ValueError(f"parse_formula: unknown function {_short(val)} in "
                                     f"{self.text}.")
                self.take("(")
                args = [self.expr()]
                while self.peek()[1] == ",":
                    self.take(",")
                    args.append(self.expr())
                self.take(")")
                return self.functions[val](*args)
            if val in self.symbols:
                return self.symbols[val]
            if val in _CONST:
                return _CONST[val]
            raise ValueError(f"parse_formula: unknown name {_short(val)} in {self.text} (known: "
                             f"{', '.join(sorted(self.symbols))}).")
        if val == "(":
            e = self.expr()
            self.take(")")
            return e
        raise ValueError(f"parse_formula: unexpected {val!r} in {self.text}.")


def parse_formula(text: str, variables: Sequence[str] | Mapping[str, sympy.Symbol], *,
                  functions: Mapping | None = None):
    """Parses an infix formula into sympy without evaluating any code.

    Args:
      text: e.g. `"mom*(1+chi)*B"`, `"(h/(2*pi))*omega"`, or a peer's model string
        (`"mul(X0, sin(X1))"`, `"(1.5 * x) ^ 2"`).
      variables: allowed names (real sympy symbols are made for them) or a mapping
        name -> symbol.
      functions: optional overrides of the function whitelist (name -> sympy callable), e.g.
        gplearn's protected `log` as `log(Abs(x))`.

    Returns:
      The sympy expression.

    Raises:
      ValueError: unknown names / functions / characters, or a syntax error.

    Example:
      >>> parse_formula("q*v*r/2", ["q", "v", "r"])
      q*r*v/2
    """
    if not isinstance(text, str):
        raise TypeError(f"parse_formula: `text` must be a str, got {type(text).__name__}.")
    if isinstance(variables, Mapping):
        symbols = dict(variables)
    else:
        symbols = {v: sympy.Symbol(v, real=True) for v in variables}
    fns = dict(FORMULA_FUNCTIONS, **(functions or {}))
    return _FormulaParser(text, symbols, fns).parse()


_NP_FUNCS = {sympy.sin: np.sin, sympy.cos: np.cos, sympy.tan: np.tan, sympy.exp: np.exp,
             sympy.log: np.log, sympy.tanh: np.tanh, sympy.asin: np.arcsin,
             sympy.acos: np.arccos, sympy.atan: np.arctan, sympy.Abs: np.abs,
             sympy.cot: lambda a: 1.0 / np.tan(a)}


def sympy_numeric(expr, data: Mapping[str, np.ndarray]) -> np.ndarray:
    """Evaluates a sympy expression on arrays by walking its tree (float64, no codegen)."""
    n = len(next(iter(data.values())))

    def go(e):
        if e.is_Symbol:
            if e.name not in data:
                raise ValueError(f"sympy_numeric: no data for {e.name!r}.")
            return np.asarray(data[e.name], np.float64)
        if e.is_Number or e.is_NumberSymbol:
            return np.full(n, float(e))
        if e.is_Add:
            return sum(go(a) for a in e.args)
        if e.is_Mul:
            out = np.ones(n)
            for a in e.args:
                out = out * go(a)
            return out
        if e.is_Pow:
            return np.power(go(e.args[0]), go(e.args[1]))
        f = _NP_FUNCS.get(e.func)
        if f is None:
            raise ValueError(f"sympy_numeric: unsupported {e.func}.")
        return f(*[go(a) for a in e.args])

    with np.errstate(all="ignore"):
        return np.broadcast_to(go(expr), (n,)).astype(np.float64)


def round_floats(expr, sig: int = 3):
    """Rounds every number of an expression (pi included) to `sig` significant figures;
    exponents that are integers or halves stay exact."""
    def r(v):
        return float(f"{float(v):.{sig}g}")

    def go(e):
        if e.is_Pow:
            b, x = e.args
            if x.is_Rational and (2 * x).is_Integer:
                return go(b) ** x
            return go(b) ** go(x)
        if e.is_Integer:
            return e
        if e.is_Number or e.is_NumberSymbol:
            v = r(e)
            return sympy.Integer(int(v)) if v == int(v) and abs(v) < 1e6 else sympy.Float(v)
        if not e.args:
            return e
        return e.func(*[go(a) for a in e.args])
    return go(expr)


def model_size(expr) -> int:
    """Nodes of a sympy expression tree (SRBench's model size)."""
    return sum(1 for _ in sympy.preorder_traversal(expr))


def r2_score(pred: np.ndarray, y: np.ndarray) -> float:
    pred = np.asarray(pred, np.float64)
    y = np.asarray(y, np.float64)
    if not np.all(np.isfinite(pred)):
        return -math.inf
    ss = np.sum((y - y.mean()) ** 2)
    return float(1.0 - np.sum((y - pred) ** 2) / ss) if ss > 0 else 0.0


def exact_recovery(model, truth, ranges: Mapping[str, tuple[float, float]], *,
                   sig: int = 3, seed: int = 0) -> bool:
    """Whether `model` recovers `truth` exactly (SRBench's symbolic-solution rule).

    True when `judge` gives "symbolic" or "numeric" (see there).

    Args:
      model, truth: sympy expressions over the variables of `ranges`.
      ranges: variable name -> (low, high): the numeric check samples there, and a symbol is
        positive (negative) when its range is.
      sig: significant figures of the constants.
    """
    return judge(model, truth, ranges, sig=sig, seed=seed) != "no"


SIMPLIFY_SECONDS = 10.0  # most seconds sympy may take to confirm one verdict


def judge(model, truth, ranges: Mapping[str, tuple[float, float]], *, sig: int = 3,
          seed: int = 0) -> str:
    """SRBench's exact-recovery verdict: `"symbolic"`, `"numeric"` or `"no"`.

    Both expressions get one symbol per variable, positive where its range is positive
    (negative where negative, else real), so `sqrt(c**2)` is `c`; every constant is rounded to
    `sig` significant figures and made an exact rational (`0.5` -> `1/2`, so `sin(0.5*k*d)`
    and `sin(k*d/2)` are the same). Then the difference `model - truth` or the ratio
    `model / truth` must be a constant: first numerically (200 points in the ranges, float64,
    relative spread <= 1e-6), then symbolically with `sympy.simplify` (of the expression, or
    of each of its partial derivatives, which must be 0).

    Returns:
      "symbolic": the difference or the ratio simplifies to a constant;
      "numeric": numerically constant, and too large (> 60 nodes) to simplify, or `simplify`
        ran out of its `SIMPLIFY_SECONDS`;
      "no": otherwise (a model that cannot be evaluated included).
    """
    if model is None:
        return "no"
    try:
        return _judge(model, truth, ranges, sig, seed)
    except (TypeError, ValueError, ArithmeticError, RecursionError, AttributeError):
        return "no"  # e.g. a peer's model with a huge integer power


def _symbol(name, lo_hi):
    lo, hi = lo_hi if lo_hi is not None else (-1.0, 1.0)
    if lo > 0:
        return sympy.Symbol(name, positive=True)
    if hi < 0:
        return sympy.Symbol(name, negative=True)
    return sympy.Symbol(name, real=True)


def _exact_constants(e, sig):
    """`round_floats(e, sig)` with every float made the rational of its decimal digits."""
    e = round_floats(e, sig)
    return e.xreplace({f: sympy.Rational(repr(float(f))) for f in e.atoms(sympy.Float)})


def _constant_spread(a, b):
    """Relative spread of a - b and of a / b (numeric arrays): `(diff, ratio)`."""
    ok = np.isfinite(a) & np.isfinite(b)
    if ok.mean() < 0.9:
        return math.inf, math.inf
    a, b = a[ok], b[ok]
    scale = max(float(np.std(b)), 1e-12 * float(np.max(np.abs(b), initial=0.0)), 1e-300)
    diff = float(np.std(a - b)) / scale
    with np.errstate(all="ignore"):
        q = a / b
    q = q[np.isfinite(q)]
    ratio = float(np.std(q) / abs(np.mean(q))) if len(q) > 0.9 * len(a) and \
        np.mean(q) != 0 else math.inf
    return diff, ratio


def _judge(model, truth, ranges, sig, seed):
    def canon(e):
        return e.xreplace({s: _symbol(s.name, ranges.get(s.name)) for s in e.free_symbols})
    try:
        model, truth = canon(model), canon(truth)
        m = _exact_constants((sympy.expand(model) if model_size(model) < 200 else
                              model).evalf(), sig)
        t = _exact_constants(sympy.expand(truth).evalf(), sig)
    except (TypeError, ValueError, RecursionError):
        return "no"
    rng = np.random.default_rng(seed)
    data = {k: rng.uniform(lo, hi, 200) for k, (lo, hi) in ranges.items()}
    try:
        vm, vt = sympy_numeric(m, data), sympy_numeric(t, data)
    except ValueError:
        return "no"
    diff, ratio = _constant_spread(vm, vt)
    if min(diff, ratio) > 1e-6:
        return "no"
    if model_size(m) > 60:
        return "numeric"  # numerically constant; too large to confirm symbolically in time
    tests = [m - t] if diff <= 1e-6 else []
    tests += [m / t] if ratio <= 1e-6 else []
    fired = []  # sympy may swallow the TimeoutError: the alarm's flag decides
    try:
        with _time_limit(SIMPLIFY_SECONDS, fired):
            for e in tests:
                if _is_constant(e, ranges):
                    return "numeric" if fired else "symbolic"
    except TimeoutError:
        return "numeric"
    return "numeric" if fired else "no"


def _is_constant(e, ranges) -> bool:
    """`simplify(e)` is free of the variables, or every partial derivative simplifies to 0
    (`simplify` alone misses `4*U*sin(k*d/2)**2 - 2*U*(1 - cos(k*d)) + 3/2`)."""
    variables = [s for s in e.free_symbols if s.name in ranges]
    if not any(s.name in ranges for s in sympy.simplify(e).free_symbols):
        return True
    return all(sympy.simplify(sympy.diff(e, s)) == 0 for s in variables)


@contextlib.contextmanager
def _time_limit(seconds, fired: list):
    """Raises TimeoutError in the block after `seconds` and appends to `fired` (main thread;
    elsewhere no limit)."""
    if threading.current_thread() is not threading.main_thread() or \
            not hasattr(signal, "setitimer"):
        yield
        return

    def alarm(*_):
        fired.append(True)
        raise TimeoutError

    old = signal.signal(signal.SIGALRM, alarm)
    signal.setitimer(signal.ITIMER_REAL, seconds)
    try:
        yield
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, old)


# ----------------------------------------------------------------------------- Feynman
FEYNMAN_15 = ("I.12.1", "I.12.5", "I.14.3", "I.43.31", "II.27.18", "I.25.13", "I.29.4",
              "I.18.12", "II.37.1", "I.39.1", "II.27.16", "I.18.14", "II.34.2", "I.43.16",
              "I.34.27")


@dataclasses.dataclass(frozen=True)
class FeynmanProblem:
    name: str
    output: str
    formula: str
    variables: tuple[str, ...]
    ranges: tuple[tuple[float, float], ...]

    def truth(self):
        return parse_formula(self.formula, self.variables)


def feynman_problems(csv_path: str, names: Sequence[str] = FEYNMAN_15) -> list[FeynmanProblem]:
    """Reads the named equations (formula text and ranges) from FeynmanEquations.csv."""
    rows = {}
    with open(csv_path, newline="") as f:
        for row in csv.reader(f):
            if row and row[0] in names:
                rows[row[0]] = row
    out = []
    for name in names:
        if name not in rows:
            raise ValueError(f"feynman_problems: {name!r} is not in {csv_path}.")
        row = rows[name]
        nv = int(row[5])
        vs, rs = [], []
        for i in range(nv):
            vs.append(row[6 + 3 * i])
            rs.append((float(row[7 + 3 * i]), float(row[8 + 3 * i])))
        out.append(FeynmanProblem(name, row[3], row[4], tuple(vs), tuple(rs)))
    return out


def _noisy(y, noise, rng):
    if noise <= 0:
        return y
    return y + noise * np.sqrt(np.mean(y ** 2)) * rng.standard_normal(y.shape)


def feynman_data(problem: FeynmanProblem, n: int, rng: np.random.Generator,
                 noise: float = 0.0):
    """`(X dict name -> [n], y [n] noisy, y_clean [n])` sampled uniformly in the ranges."""
    X = {v: rng.uniform(lo, hi, n) for v, (lo, hi) in zip(problem.variables, problem.ranges,
                                                          strict=True)}
    y = sympy_numeric(problem.truth(), X)
    return X, _noisy(y, noise, rng), y


# ----------------------------------------------------------------------------- Strogatz
@dataclasses.dataclass(frozen=True)
class StrogatzSystem:
    name: str
    rhs: tuple[str, str]  # x' and y' as formulas in x, y
    inits: tuple[tuple[float, float], ...]
    t_end: float = 10.0

    def truth(self, i: int):
        return parse_formula(self.rhs[i], ("x", "y"))


STROGATZ = (
    StrogatzSystem("bacres", ("20 - x - x*y/(1 + 0.5*x**2)", "10 - x*y/(1 + 0.5*x**2)"),
                   ((5, 10), (1, 3), (8, 2), (3, 7))),
    StrogatzSystem("barmag", ("0.5*sin(x - y) - sin(x)", "0.5*sin(y - x) - sin(y)"),
                   ((1, 2), (-2, 1), (0.5, -1), (2.5, -2))),
    StrogatzSystem("glider", ("-0.05*x**2 - sin(y)", "x - cos(y)/x"),
                   ((5, 0.5), (2, -1), (8, 1.5), (3, 2.5)), t_end=5.0),
    StrogatzSystem("lv", ("3*x - 2*x*y - x**2", "2*y - x*y - y**2"),
                   ((1, 1), (2, 0.5), (0.5, 2), (3, 3))),
    StrogatzSystem("predprey", ("x*(4 - x - y/(1 + x))", "y*(x/(1 + x) - 0.075*y)"),
                   ((1, 1), (3, 2), (2, 4), (0.5, 0.5))),
    StrogatzSystem("shearflow", ("cot(y)*cos(x)", "(cos(y)**2 + 0.1*sin(y)**2)*sin(x)"),
                   ((1, 1), (-1, 2), (2, 0.5), (0.5, 2.5)), t_end=5.0),
    StrogatzSystem("vdp", ("10*(y - (1/3)*(x**3 - x))", "-(1/10)*x"),
                   ((2, 0), (-1, 1), (0.5, -0.5), (1.5, 0.5))),
)


def strogatz_data(system: StrogatzSystem, rng: np.random.Generator, *, points: int = 100,
                  noise: float = 0.0):
    """Integrates a system from its initial conditions (scipy RK45, rtol 1e-9).

    Returns:
      `(X {"x", "y"} [N], targets [(y_noisy, y_clean)] for x' and y')`, N <= 4 * points
      (states where a right-hand side is singular or non-finite are dropped).
    """
    from scipy.integrate import solve_ivp
    f = [system.truth(0), system.truth(1)]

    def rhs(_, s):
        d = {"x": np.array([s[0]]), "y": np.array([s[1]])}
        return [float(sympy_numeric(g, d)[0]) for g in f]

    xs, ys = [], []
    for x0, y0 in system.inits:
        t_eval = np.linspace(0.0, system.t_end, points)
        sol = solve_ivp(rhs, (0.0, system.t_end), [x0, y0], t_eval=t_eval, rtol=1e-9,
                        atol=1e-9, method="RK45")
        xs.append(sol.y[0])
        ys.append(sol.y[1])
    X = {"x": np.concatenate(xs), "y": np.concatenate(ys)}
    d = [sympy_numeric(g, X) for g in f]
    keep = np.isfinite(d[0]) & np.isfinite(d[1]) & (np.abs(d[0]) < 1e3) & (np.abs(d[1]) < 1e3)
    if system.name == "shearflow":
        keep &= np.abs(np.sin(X["y"])) > 0.05
    if system.name == "glider":
        keep &= np.abs(X["x"]) > 0.1
    X = {k: v[keep] for k, v in X.items()}
    return X, [(_noisy(di[keep], noise, rng), di[keep]) for di in d]
