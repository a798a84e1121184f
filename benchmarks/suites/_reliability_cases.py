"""Bad-input and numerical-fault cases of the subpackages' public entry points (issue 9).

Each case is something a user can get wrong; the expected answer is an exception of a given
type whose message matches a pattern naming the argument (and, for the parser, the line,
column and offending token), or, for numerical faults, a result that passes a check (no NaN).
The `reliability` suite runs them and `tests/reliability/test_bad_input.py` asserts them.
"""

from __future__ import annotations

import dataclasses
import functools
import warnings
from collections.abc import Callable
from dataclasses import dataclass

import jax
import jax.numpy as jnp
import numpy as np


@dataclass(frozen=True)
class Case:
    """One reliability case.

    Attributes:
      area: the subsystem, e.g. `"pm.parse"`.
      name: what is wrong.
      expected: the exception type, or `None` when `run` must return normally.
      pattern: a regex the message must match (exceptions), or a description (`check`).
      run: the call.
      check: for `expected=None`: `check(result) -> bool`.
      show: for `expected=None`: `show(result) -> str`, the observed column.
      cls: the failure class the case guards against (issue 24's classes, `CLASSES`);
        empty: derived from the area (`case_class`).
    """

    area: str
    name: str
    expected: type[BaseException] | None
    pattern: str
    run: Callable[[], object]
    check: Callable[[object], bool] | None = None
    show: Callable[[object], str] | None = None
    cls: str = ""


# Issue 24's failure classes, in the order the suite's table lists them.
SILENT = "silent wrong result"
DEEP = "crash deep inside"
LATE = "late error"
RAW = "raw error naming nothing"
LENIENT = "lenient conversion"
BAD_INPUT = "bad input (named error)"
FAULT = "program / file fault"
NUMERICAL = "numerical fault"
REPRO = "determinism & resume"
CLASSES = (SILENT, DEEP, LATE, RAW, LENIENT, BAD_INPUT, FAULT, NUMERICAL, REPRO)


def case_class(case: Case) -> str:
    """The case's failure class: its own `cls`, or one derived from its area."""
    if case.cls:
        return case.cls
    if case.area in ("determinism", "resume", "sharding") and case.expected is None:
        return REPRO
    if case.area == "numerical" or case.expected is None:
        return NUMERICAL
    if case.area in ("host_program", "checkpoint"):
        return FAULT
    return BAD_INPUT


T = 10


@functools.cache
def _x():
    return np.linspace(0.0, 1.0, T, dtype=np.float32)


def _trace(**kw):
    from jaxabs import pimachine as pm
    args = {"variables": {"x": _x()}, "actions": ["accel"] * T, "thetas": np.zeros(T)}
    args.update(kw)
    return pm.Trace(**args)


def _parse(text):
    from jaxabs import pimachine as pm
    return lambda: pm.parse(text)


def pimachine_cases() -> list[Case]:
    from jaxabs import pimachine as pm

    spec = lambda **kw: (lambda: pm.Spec(**{"actions": {"accel": 1}, **kw}))  # noqa: E731
    induce = lambda tr, sp, **kw: (  # noqa: E731
        lambda: pm.induce(tr(), sp, **{"key": jax.random.key(0), "max_iterations": 1, **kw}))
    P = pm.ParseError
    return [
        Case("pm.parse", "empty text", P, r"empty program at line 1, column 1", _parse("")),
        Case("pm.parse", "unclosed parenthesis", P, r"unclosed `\(accel` at line 1, column 2",
             _parse("(accel (+ x 1.0)")),
        Case("pm.parse", "unknown function on line 2", P,
             r"unknown function 'foo'.* at line 2, column 9", _parse("(accel\n  (+ x (foo 1)))")),
        Case("pm.parse", "token after the program", P,
             r"unexpected 'y' after the end of the program at line 1, column 11",
             _parse("(accel x) y")),
        Case("pm.parse", "wrong arity", P, r"function `\+` takes 2 arguments, got 1 at line 1",
             _parse("(accel (+ x))")),
        Case("pm.parse", "number out of float32 range", P,
             r"number '1e40' is out of float32 range at line 1, column 8", _parse("(accel 1e40)")),
        Case("pm.parse", "symbol in a vector literal", P,
             r"vector literals hold numbers only, found 'x' at line 1, column 11",
             _parse("(accel [1 x])")),
        Case("pm.parse", "action inside an expression", P, r"`do` is only allowed at the top",
             _parse("(accel (do x))")),
        Case("pm.parse", "not an action at the top", P, r"a program must be an action.*found 'x'",
             _parse("x")),
        Case("pm.parse", "text not a str", TypeError, r"parse: `text` must be a str, got int",
             lambda: pm.parse(3)),
        Case("pm.Trace", "thetas rows != actions", ValueError,
             r"`thetas` must be an array with one row per action \(10 rows\), got 9 rows",
             lambda: _trace(thetas=np.zeros(T - 1))),
        Case("pm.Trace", "memory shorter than actions", ValueError,
             r"`variables` must be as long as `actions` \(at least 11 steps\), got 10 steps",
             lambda: _trace(actions=["accel"] * (T + 1), thetas=np.zeros(T + 1))),
        Case("pm.Trace", "variables of different lengths", ValueError,
             r"`variables\['x'\]`, `variables\['v'\]` must have the same length along axis 0, got "
             r"`variables\['x'\]` 10, `variables\['v'\]` 5",
             lambda: _trace(variables={"x": _x(), "v": _x()[:5]})),
        Case("pm.Trace", "NaN in a variable", ValueError, r"must be finite",
             lambda: _trace(variables={"x": np.where(_x() > 0.5, np.nan, _x())})),
        Case("pm.Trace", "inf in thetas", ValueError, r"must be finite",
             lambda: _trace(thetas=np.full(T, np.inf))),
        Case("pm.Trace", "3-D variable", ValueError,
             r"`variables\['x'\]` must be an array of rank 1 or 2, got shape \(10, 1, 1\)",
             lambda: _trace(variables={"x": np.zeros((T, 1, 1))})),
        Case("pm.Trace", "non-numeric variable", TypeError,
             r"`variables\['x'\]` must be a numeric \(float or int\) array, got dtype <U1",
             lambda: _trace(variables={"x": ["a"] * T})),
        Case("pm.Trace", "no actions", ValueError,
             r"`actions` must be a non-empty sequence of action names, got none",
             lambda: _trace(variables={"x": np.zeros((1, 1))}, actions=[],
                            thetas=np.zeros((0, 1)))),
        Case("pm.Trace", "action name not a str", TypeError,
             r"`actions\[0\]` must be a str name, got int 1", lambda: _trace(actions=[1] * T)),
        Case("pm.Trace", "actions given as one str", TypeError,
             r"`actions` must be a sequence of action names, got str",
             lambda: _trace(actions="a" * T)),
        Case("pm.Trace", "variable named like a keyword", ValueError,
             r"`variables` must be a name that is not reserved, got str 'let'",
             lambda: _trace(variables={"let": _x()})),
        Case("pm.Trace", "empty variables", ValueError, r"`variables` must be a non-empty dict",
             lambda: _trace(variables={})),
        Case("pm.Spec", "no actions", ValueError, r"`actions` must be a non-empty dict",
             spec(actions={})),
        Case("pm.Spec", "action dimension 0", ValueError,
             r"`actions\['accel'\]` must be an int >= 1, got int 0", spec(actions={"accel": 0})),
        Case("pm.Spec", "unknown function", ValueError, r"unknown function 'sinh'",
             spec(functions=("sinh",))),
        Case("pm.Spec", "unknown mode", ValueError,
             r"`mode` must be one of 'per_step', 'sequence'",
             spec(mode="seq")),
        Case("pm.Spec", "e_max NaN", ValueError,
             r"`e_max` must be a finite real number, got float nan",
             spec(e_max=float("nan"))),
        Case("pm.Spec", "d_max negative", ValueError,
             r"`d_max` must be a real number > 0.0, got float -1.0",
             spec(d_max=-1.0)),
        Case("pm.SearchConfig", "restarts not an int", TypeError, r"`restarts` must be an int "
             r".*got float 2.5", lambda: pm.SearchConfig(restarts=2.5)),
        Case("pm.SearchConfig", "batch_size 0", ValueError, r"`batch_size` must be an int >= 1",
             lambda: pm.SearchConfig(batch_size=0)),
        Case("pm.Spec", "two complexity weights", ValueError,
             r"`complexity_weights` must be 3 weights",
             spec(complexity_weights=(1.0, 2.0))),
        Case("pm.induce", "trace action missing from the Spec", ValueError,
             r"trace actions \['accel'\] are not in `spec.actions`",
             induce(_trace, pm.Spec(actions={"move": 1}))),
        Case("pm.induce", "thetas wider than the Spec's actions", ValueError,
             r"thetas have D=3 > the largest action dimension 1",
             induce(lambda: _trace(thetas=np.zeros((T, 3))), pm.Spec(actions={"accel": 1}))),
        Case("pm.induce", "int key", TypeError, r"`key` must be a PRNG key",
             induce(_trace, pm.Spec(actions={"accel": 1}), key=0)),
        Case("pm.induce", "max_iterations 0", ValueError, r"`max_iterations` must be an int >= 1",
             induce(_trace, pm.Spec(actions={"accel": 1}), max_iterations=0)),
        Case("pm.induce", "trace not a Trace", TypeError, r"`trace` must be a pm.Trace",
             induce(lambda: {"x": _x()}, pm.Spec(actions={"accel": 1}))),
        Case("pm.execute", "unknown variable", TypeError,
             r"unknown variable `v` \(memory holds: x\)",
             lambda: pm.execute(pm.parse("(accel (* 2.0 v))"), _trace())),
        Case("pm.execute", "dimension mismatch", TypeError,
             r"action `accel` takes a parameter of dimension 1, but its argument `\[1.0 2.0\]` has "
             r"dimension 2", lambda: pm.execute(pm.parse("(accel [1 2])"), _trace(),
                                                pm.Spec(actions={"accel": 1}))),
        Case("pm.execute", "program given as text", TypeError, r"`program` must be a pm.Program",
             lambda: pm.execute("(accel x)", _trace())),
    ]


def _deep_call(n):
    from jaxabs import pimachine as pm
    e = pm.Var("x")
    for _ in range(n):
        e = pm.Call("sin", (e,))
    return pm.Program(pm.Action("accel", e))


def _err_lambda(scale):
    # a JAX-traceable action error; two of them differ only in a closed-over constant
    return lambda th, t, m, d: jnp.where(m, scale * jnp.sqrt(jnp.sum((th - t) ** 2, -1)), d)


def _resume_other_lambda():
    """A checkpoint written with one action-error lambda must not resume with another."""
    import tempfile

    from jaxabs import pimachine as pm
    x = _x()
    tr = pm.Trace({"x": x}, ["accel"] * T, np.exp(3 * x) * np.cos(7 * x))
    cfg = pm.SearchConfig(restarts=1, steps=5, batch_size=8)
    with tempfile.TemporaryDirectory() as d:
        for scale in (1.0, 2.0):
            pm.induce(tr, pm.Spec(actions={"accel": 1}, action_error=_err_lambda(scale)),
                      key=jax.random.key(0), config=cfg, max_iterations=2,
                      checkpoint_every=1, checkpoint_dir=d)


def _ckpt_file_dir():
    """`checkpoint_dir` naming a file: refused before the search runs."""
    import tempfile

    from jaxabs import pimachine as pm
    with tempfile.NamedTemporaryFile() as f:
        pm.induce(_trace(), pm.Spec(actions={"accel": 1}), key=jax.random.key(0),
                  max_iterations=1, checkpoint_dir=f.name)


def _formula(text):
    from benchmarks.suites._srbench import parse_formula
    return lambda: parse_formula(text, ["x"])


def pimachine_hostile_cases() -> list[Case]:
    """Issue 24's classes in the pi-machine's entry points (pm.*, the formula parser)."""
    from jaxabs import pimachine as pm

    spec = lambda **kw: (lambda: pm.Spec(**{"actions": {"accel": 1}, **kw}))  # noqa: E731
    induce = lambda **kw: (lambda: pm.induce(  # noqa: E731
        _trace(), pm.Spec(actions={"accel": 1}),
        **{"key": jax.random.key(0), "max_iterations": 1, **kw}))
    deep = "(accel " + "(sin " * 500 + "x" + ")" * 501
    ok_deep = _deep_call(pm.MAX_DEPTH - 1)
    x = _x()
    return [
        # silent wrong results -> a clear error
        Case("pm.Spec", "e_max inf (matched any law)", ValueError,
             r"pm.Spec: `e_max` must be a finite real number, got float inf",
             spec(e_max=float("inf")), cls=SILENT),
        Case("pm.Spec", "loss_weight NaN", ValueError, r"`loss_weight` must be a finite",
             spec(loss_weight=float("nan")), cls=SILENT),
        Case("pm.Spec", "complexity_weights with NaN", ValueError,
             r"`complexity_weights\[0\]` must be a finite real number",
             spec(complexity_weights=(float("nan"), 5.0, 1.0)), cls=SILENT),
        Case("pm.Trace", "complex variable (was truncated)", TypeError,
             r"`variables\['x'\]` must be a real array \(complex is never truncated",
             lambda: _trace(variables={"x": x + 1j * x}), cls=SILENT),
        Case("pm.Trace", "complex thetas", TypeError, r"`thetas` must be a real array",
             lambda: _trace(thetas=np.zeros(T, np.complex64)), cls=SILENT),
        Case("pm.Trace", "zero-width variable [T, 0]", ValueError,
             r"`variables\['x'\]` must be an array without zero-width axes, got shape \(10, 0\)",
             lambda: _trace(variables={"x": np.zeros((T, 0))}), cls=SILENT),
        Case("pm.Trace", "zero-width thetas [T, 0]", ValueError,
             r"`thetas` must be an array without zero-width axes",
             lambda: _trace(thetas=np.zeros((T, 0))), cls=SILENT),
        Case("pm.induce", "a batch of PRNG keys", ValueError,
             r"induce: `key` must be one PRNG key, not a batch",
             induce(key=jax.random.split(jax.random.key(0), 3)), cls=SILENT),
        Case("pm.induce", "resume with a different action-error lambda", ValueError,
             r"holds ckpt_\d+.msgpack of a different search", _resume_other_lambda, cls=SILENT),
        # crashes deep inside -> a bounded error at the boundary
        Case("pm.parse", "program nested 500 levels", pm.ParseError,
             r"nested more than pm.MAX_DEPTH = 100 brackets deep", lambda: pm.parse(deep),
             cls=DEEP),
        Case("pm.Call", "constructed tree nested 1000 levels", ValueError,
             r"Call: the program is nested 101 levels deep, more than pm.MAX_DEPTH",
             lambda: _deep_call(1000), cls=DEEP),
        Case("pm.Program", "str / == / depth / complexity at MAX_DEPTH", None,
             "print, re-parse, compare and measure at the largest depth",
             lambda: (pm.parse(str(ok_deep)) == ok_deep, ok_deep.depth, ok_deep.complexity()),
             check=lambda r: r == (True, 99, 991.0), show=str, cls=DEEP),
        Case("pm.parse", "text over MAX_TEXT", pm.ParseError,
             r"has 150000 characters, more than pm.MAX_TEXT",
             lambda: pm.parse("(a x)" * 30000), cls=DEEP),
        Case("parse_formula", "exponent bomb 9**9**9**9", ValueError,
             r"exponents must be at most 1000 in magnitude", _formula("9**9**9**9"), cls=DEEP),
        Case("parse_formula", "digit bomb (9**1000)**1000", ValueError,
             r"would have more than 10000 digits", _formula("(9**1000)**1000"), cls=DEEP),
        Case("parse_formula", "2000 nested brackets", ValueError,
             r"nested more than 100 levels deep", _formula("(" * 2000 + "x" + ")" * 2000),
             cls=DEEP),
        Case("pm.regress", "2-D input (was flattened)", ValueError,
             r"pm.regress: `X\['x'\]` must be an array of rank 1, got shape \(10, 2\)",
             lambda: pm.regress({"x": np.ones((T, 2))}, x, key=jax.random.key(0)), cls=DEEP),
        Case("pm.regress", "X and y of different lengths", ValueError,
             r"must have the same length along axis 0",
             lambda: pm.regress({"x": x}, x[:5], key=jax.random.key(0)), cls=DEEP),
        # late errors -> checked before any work
        Case("pm.induce", "checkpoint_dir is a file", ValueError,
             r"induce: `checkpoint_dir` must be a directory, got .*an existing file",
             _ckpt_file_dir, cls=LATE),
        # raw errors -> named
        Case("pm.Spec", "e_max given as a str", TypeError,
             r"pm.Spec: `e_max` must be a real number, got str '0.1'", spec(e_max="0.1"),
             cls=RAW),
        Case("pm.induce", "max_iterations given as a str", TypeError,
             r"induce: `max_iterations` must be an int", induce(max_iterations="5"), cls=RAW),
        Case("pm.SearchConfig", "steps given as a str", TypeError,
             r"pm.SearchConfig: `steps` must be an int", lambda: pm.SearchConfig(steps="100"),
             cls=RAW),
        Case("pm.induce", "max_seconds given as a str", TypeError,
             r"induce: `max_seconds` must be a real number", induce(max_seconds="1"), cls=RAW),
        # lenient conversions -> refused
        Case("pm.Trace", "action name with a space", ValueError,
             r"`actions\[0\]` must be a symbol that prints and parses back",
             lambda: _trace(actions=["a b"] * T), cls=LENIENT),
        Case("pm.Trace", "empty action name", ValueError, r"`actions\[0\]` must be a non-empty",
             lambda: _trace(actions=[""] * T), cls=LENIENT),
        Case("pm.Trace", "action named `do`", ValueError,
             r"`actions\[0\]` must be a name that is not reserved, got str 'do'",
             lambda: _trace(actions=["do"] * T), cls=LENIENT),
        Case("pm.Trace", "non-printable variable name", ValueError,
             r"`variables` must be a name matching", lambda: _trace(variables={"x\x00": x}),
             cls=LENIENT),
        Case("pm.Spec", "action name with a space", ValueError,
             r"pm.Spec: `actions` must be a symbol that prints and parses back",
             lambda: pm.Spec(actions={"a b": 1}), cls=LENIENT),
        Case("pm.Spec", "action named like a function", ValueError,
             r"pm.Spec: `actions` must be a name that is not reserved, got str 'sin'",
             lambda: pm.Spec(actions={"sin": 1}), cls=LENIENT),
        Case("pm.Spec", "action dimension 1.0 (float)", TypeError,
             r"`actions\['accel'\]` must be an int \(a float is never truncated",
             lambda: pm.Spec(actions={"accel": 1.0}), cls=LENIENT),
        Case("pm.SearchConfig", "restarts True (bool)", TypeError,
             r"`restarts` must be an int, not a bool", lambda: pm.SearchConfig(restarts=True),
             cls=LENIENT),
        Case("pm.induce", "max_iterations 2.7", TypeError,
             r"`max_iterations` must be an int \(a float is never truncated",
             induce(max_iterations=2.7), cls=LENIENT),
    ]


# ----------------------------------------------------------------------------- perceptor
def _tiny_config(**kw):
    from jaxabs import perceptor as pc
    args = {"iterations": 2, "num_episodes": 2, "episode_length": 5, "conv_features": (4,),
            "hidden": 8, "chunk_size": 1, "verbose": False}
    args.update(kw)
    return pc.TrainConfig(**args)


class _NoReset:
    observation_size = 4

    def step(self, state, action):
        return state


class _DictReset(_NoReset):
    def reset(self, key):
        return {"obs": jnp.zeros(4)}


class _WrongObs(_NoReset):
    def reset(self, key):
        from brax.envs.base import State
        return State(None, jnp.zeros(5), jnp.zeros(()), jnp.zeros(()), {}, {})


class _StepChangesDtype(_NoReset):
    def reset(self, key):
        from brax.envs.base import State
        return State(None, jnp.zeros(4), jnp.zeros(()), jnp.zeros(()), {}, {})

    def step(self, state, action):
        return state.replace(done=jnp.zeros((), bool))


def _untrained_state(env, symbols):
    """A `PerceptorState` without parameters (the shape check comes before any use)."""
    from jaxabs import perceptor as pc
    net = pc.PerceptorNet(obs_shape=tuple(env.observation_size),
                          num_outputs=symbols.num_outputs, conv_features=(4,), hidden=8)
    return pc.PerceptorState(params=None, opt_state=None, step=jnp.zeros((), jnp.int32),
                             key=jnp.zeros((2,), jnp.uint32), network=net, symbols=symbols)


def perceptor_cases() -> list[Case]:
    from jaxabs import perceptor as pc
    check_env, check_program = pc.check_env, pc.check_program

    env = pc.envs.CartPoleTwin()
    g4 = pc.GaussianSymbols(4)
    key = jax.random.key(0)
    train = lambda **kw: (lambda: pc.train(  # noqa: E731
        **{"env": env, "program": None, "symbols": g4, "key": key, "config": _tiny_config(),
           **kw}))
    prog = lambda fn, n=2: (lambda: check_program(env, fn, g4, num_episodes=n))  # noqa: E731
    return [
        Case("pc.train", "config given as a dict", TypeError,
             r"`config` must be a TrainConfig, got dict", train(config={"iterations": 2})),
        Case("pc.train", "symbols given as an int", TypeError,
             r"`symbols` must be a GaussianSymbols or CategoricalSymbols, got int",
             train(symbols=4)),
        Case("pc.train", "program not callable", TypeError, r"`program` must be callable, got int",
             train(program=3)),
        Case("pc.TrainConfig", "iterations given as a str", TypeError,
             r"`iterations` must be an int, got str '2'",
             lambda: pc.TrainConfig(iterations="2"), cls=RAW),
        Case("pc.TrainConfig", "num_episodes 0", ValueError, r"`num_episodes` must be an int >= 1",
             lambda: pc.TrainConfig(num_episodes=0)),
        Case("pc.TrainConfig", "gamma 1.5", ValueError, r"`gamma` must be in \[0, 1\], got 1.5",
             lambda: pc.TrainConfig(gamma=1.5)),
        Case("pc.TrainConfig", "learning rate 0", ValueError, r"`learning_rate` must be > 0",
             lambda: pc.TrainConfig(learning_rate=0.0)),
        Case("pc.GaussianSymbols", "dim 0", ValueError, r"`dim` must be a positive int, got 0",
             lambda: pc.GaussianSymbols(0)),
        Case("pc.CategoricalSymbols", "no sizes", ValueError, r"`sizes` must be ints >= 2",
             lambda: pc.CategoricalSymbols(())),
        Case("pc.perceive", "observation of another shape", ValueError,
             r"`obs` must be \[\*O\] or \[B, \*O\] with O = \(32, 128, 4\), got \(3, 3\)",
             lambda: pc.perceive(_untrained_state(env, g4), jnp.zeros((3, 3)))),
        Case("env protocol", "env class instead of instance", TypeError,
             r"must be an env instance, got the class CartPoleTwin",
             lambda: check_env(pc.envs.CartPoleTwin)),
        Case("env protocol", "no reset method", TypeError,
             r"Brax's Env protocol .* _NoReset has no callable `reset`",
             lambda: check_env(_NoReset())),
        Case("env protocol", "reset returns a dict", TypeError,
             r"must return a brax State .* returned dict without obs, reward, done, info",
             lambda: check_env(_DictReset())),
        Case("env protocol", "obs shape != observation_size", ValueError,
             r"`env.reset\(key\).obs` has shape \(5,\) but `env.observation_size` is \(4,\)",
             lambda: check_env(_WrongObs())),
        Case("env protocol", "step changes a dtype", ValueError,
             r"`env.step` changed state.done from float32\[\] \(reset\) to bool\[\]",
             lambda: check_program(_StepChangesDtype(), lambda s: s, pc.GaussianSymbols(1),
                                   num_episodes=2)),
        Case("program", "actions of the wrong shape", ValueError,
             r"`env.step` of CartPoleTwin rejected the actions .*float32\[2, 3\]",
             prog(lambda s: jnp.zeros((s.shape[0], 3)))),
        Case("program", "no batch axis", ValueError,
             r"must return actions \[N, \*A\] with N=2 .* got float32\[1, 1\]",
             prog(lambda s: jnp.zeros((1, 1)))),
        Case("program", "fails on the symbols' shape", ValueError,
             r"failed on symbols float32\[2, 4\]", prog(lambda s: s @ jnp.zeros((3, 1)))),
    ]


# ----------------------------------------------------------------------------- glide
_PLAN = (("pick", "cube-1", "cube-1-loc"), ("place", "cube-1", "building-area"))
_PLAN2 = (("pick", "cube-2", "cube-2-loc"), ("place", "cube-2", "building-area"))


@functools.cache
def _fix():
    return np.random.default_rng(0).uniform(size=(20, 2)).astype(np.float32)


def glide_cases() -> list[Case]:
    from jaxabs import glide

    K = np.array([[500.0, 0, 320], [0, 500, 240], [0, 0, 1]])
    n = np.array([0.0, 0, 1])
    z2, z3, eye4 = np.zeros((3, 2)), np.zeros(3), np.eye(4)
    ray = lambda gaze=z2, k=K, pose=eye4, p0=z3, nn=n: (  # noqa: E731
        lambda: glide.ray_to_plane(gaze, k, pose, p0, nn))
    seg = lambda fix=None, plans=(_PLAN,), **kw: (lambda: glide.infer_segments(  # noqa: E731
        _fix() if fix is None else fix, list(plans),
        **{"key": jax.random.key(0), "lambda_m": 1.0, "lambda_s": 1.0, "d_max": 1.0,
           "method": "dp", **kw}))
    V = ValueError
    return [
        Case("glide.ray_to_plane", "gaze [N, 3]", V, r"`gaze_px` must be \[N, 2\], got \(3, 3\)",
             ray(gaze=np.zeros((3, 3)))),
        Case("glide.ray_to_plane", "intrinsics [3, 4]", V, r"`intrinsics` must be \[3, 3\]",
             ray(k=np.zeros((3, 4)))),
        Case("glide.ray_to_plane", "pose [3, 3]", V,
             r"`camera_to_world` must be \[4, 4\] or \[N, 4, 4\], got \(3, 3\)",
             ray(pose=np.eye(3))),
        Case("glide.ray_to_plane", "poses for another N", V, r"`camera_to_world` must be",
             ray(pose=np.stack([np.eye(4)] * 2))),
        Case("glide.ray_to_plane", "plane point [2]", V, r"`plane_point` must be \[3\], got shape "
             r"\(2,\)", ray(p0=np.zeros(2))),
        Case("glide.ray_to_plane", "zero plane normal", V, r"`plane_normal` must be non-zero",
             ray(nn=np.zeros(3))),
        Case("glide.infer_segments", "no plans", V, r"`plans` must be a non-empty list",
             seg(plans=())),
        Case("glide.infer_segments", "an empty plan", V, r"each plan must be a non-empty",
             seg(plans=((),))),
        Case("glide.infer_segments", "plan steps of 2 symbols", V,
             r"\(action, object, location\) triples", seg(plans=([("pick", "cube-1")],))),
        Case("glide.infer_segments", "too few fixations", V,
             r"need at least 4 fixations for plans of 3 segments, got 3", seg(fix=_fix()[:3])),
        Case("glide.infer_segments", "NaN fixation", V, r"`fixations` contains NaN/inf",
             seg(fix=np.where(_fix() > 0.9, np.nan, _fix()))),
        Case("glide.infer_segments", "fixations [T, 1]", V, r"`fixations` must be \[T, 2\]",
             seg(fix=_fix()[:, :1])),
        Case("glide.infer_segments", "negative lambda_m", V,
             r"`lambda_m` must be a positive finite number, got -1.0", seg(lambda_m=-1.0)),
        Case("glide.infer_segments", "d_max 0", V, r"`d_max` must be a positive finite",
             seg(d_max=0.0)),
        Case("glide.infer_segments", "prior for 3 plans, 1 given", V,
             r"`plan_log_prior` must be \[P\] = \[1\]", seg(plan_log_prior=np.zeros(3))),
        Case("glide.infer_segments", "bucket 0", V, r"`bucket` must be an int >= 1",
             seg(bucket=0)),
        Case("glide.infer_segments", "unknown method", V, r"`method` must be 'is'.* or 'mixture'",
             seg(method="hmm")),
        Case("glide.infer_segments", "num_samples 0", V, r"`num_samples` must be an int >= 1",
             seg(method="is", num_samples=0)),
        Case("glide.localise", "fixations [T, 1]", V, r"`fixations` must be \[T, 2\]",
             lambda: glide.localise(_fix()[:, :1], None)),
        Case("glide.enumerate_plans", "task given as a str", TypeError,
             r"`task` must be a TowerTask, got str", lambda: glide.enumerate_plans("tower")),
        # issue 24's classes
        Case("glide.infer_segments", "plan_log_prior [-inf, 0] (dp)", None,
             "plan probabilities finite, the impossible plan exactly 0",
             seg(plans=(_PLAN, _PLAN2), plan_log_prior=np.array([-np.inf, 0.0])),
             check=lambda r: bool(np.all(np.isfinite(r.plan_probs)) and r.plan_probs[0] == 0.0),
             show=lambda r: f"plan_probs {np.asarray(r.plan_probs).round(4).tolist()}", cls=SILENT),
        Case("glide.infer_segments", "plan_log_prior all -inf", V,
             r"gives every plan probability 0 \(all -inf\)",
             seg(plans=(_PLAN, _PLAN2), plan_log_prior=np.array([-np.inf, -np.inf])), cls=SILENT),
        Case("glide.infer_segments", "fixations, d_max and rates rescaled by 1e30 (dp)", None,
             "the same cuts as at unit scale",
             lambda: (seg()(), seg(fix=_fix() * 1e30, lambda_m=1e-30, lambda_s=1e-30,
                                   d_max=1e30)()),
             check=lambda r: bool(np.array_equal(r[0].cuts, r[1].cuts)),
             show=lambda r: f"cuts {np.asarray(r[0].cuts).tolist()} / "
                            f"{np.asarray(r[1].cuts).tolist()}", cls=SILENT),
        Case("glide.localise", "segmentation of 20 fixations, 15 given", V,
             r"`segmentation` covers 20 fixations \(its last cut\) but `fixations` has 15",
             lambda: glide.localise(_fix()[:15], seg()()), cls=SILENT),
        Case("glide.infer_segments", "complex fixations", TypeError,
             r"`fixations` must be a real array \(complex is never truncated",
             seg(fix=_fix().astype(np.complex64)), cls=SILENT),
        Case("glide.infer_segments", "a batch of 3 keys", V,
             r"`key` must be one PRNG key, not a batch", seg(key=jax.random.split(
                 jax.random.key(0), 3)), cls=SILENT),
        Case("glide.infer_segments", "num_samples 2.7", TypeError,
             r"`num_samples` must be an int \(a float is never truncated",
             seg(method="is", num_samples=2.7), cls=LENIENT),
        Case("glide.infer_segments", "lambda_m given as a str", TypeError,
             r"`lambda_m` must be a real number, got str", seg(lambda_m="1.0"), cls=RAW),
    ]


# ----------------------------------------------------------------------------- infer
def _all_finite(tree) -> bool:
    return all(bool(jnp.all(~jnp.isnan(x))) for x in jax.tree_util.tree_leaves(tree))


def _show_stats(r) -> str:
    lw = np.asarray(r.log_normalized_weights)
    return (f"ESS {float(r.ess):.4g}, log Z {float(r.log_evidence):.6g}, "
            f"NaN weights: {int(np.isnan(lw).sum())}")


def infer_cases() -> list[Case]:
    from jaxabs import infer

    def impossible(y):
        import numpyro
        import numpyro.distributions as dist
        z = numpyro.sample("z", dist.Uniform(0.0, 1.0))
        numpyro.sample("y", dist.Uniform(0.0, z), obs=y)  # y = 2 is impossible

    def underflow():
        res = infer.Importance(impossible, num_samples=64).run(jax.random.key(0), 2.0)
        return res

    return [
        Case("infer.Importance", "num_samples 0", ValueError,
             r"`num_samples` must be an int >= 1, got int 0",
             lambda: infer.Importance(infer.coin_flip_model, num_samples=0)),
        Case("infer.Importance", "model not callable", TypeError,
             r"`model` must be callable; got int", lambda: infer.Importance(3, num_samples=10)),
        Case("infer.Importance", "int key", TypeError, r"`key` must be a PRNG key",
             lambda: infer.Importance(infer.coin_flip_model, num_samples=10).run(0, 1.0)),
        Case("infer.Importance", "batch_size 0", ValueError, r"`batch_size` must be an int >= 1",
             lambda: infer.Importance(infer.coin_flip_model, num_samples=10, batch_size=0)),
        Case("infer.weight_stats", "log-weights [2, 2]", ValueError,
             r"`log_weights` must have shape \[N\]; got shape \(2, 2\)",
             lambda: infer.weight_stats(jnp.zeros((2, 2)))),
        Case("infer.weight_stats", "integer log-weights", TypeError, r"must be floating point",
             lambda: infer.weight_stats(jnp.zeros(3, jnp.int32))),
        Case("infer.resample_indices", "0 draws", ValueError, r"`num_draws` must be an int >= 1",
             lambda: infer.resample_indices(jax.random.key(0), jnp.zeros(3), 0)),
        Case("numerical", "all importance weights zero (impossible data)", None,
             "ESS 0, log Z -inf, weights 0, no NaN", underflow,
             check=lambda r: float(r.ess) == 0.0 and float(r.log_evidence) == -np.inf
             and _all_finite((r.ess, r.log_normalized_weights, r.log_evidence))
             and bool(jnp.all(r.weights == 0.0)), show=_show_stats),
        Case("numerical", "one finite log-weight among -inf", None, "ESS 1, no NaN",
             lambda: infer.weight_stats(jnp.array([-jnp.inf, -1e30, -jnp.inf])),
             check=lambda s: abs(float(s.ess) - 1.0) < 1e-6 and _all_finite(s), show=_show_stats),
        Case("numerical", "log-weights of -1e4 (underflow of exp)", None,
             "ESS N, log Z -1e4 (log-space, no underflow)",
             lambda: infer.weight_stats(jnp.full((8,), -1e4)),
             check=lambda s: abs(float(s.ess) - 8) < 0.08
             and abs(float(s.log_evidence) + 1e4) < 1e-2, show=_show_stats),
    ]


def numerical_cases() -> list[Case]:
    """Numerical faults in the drivers: overflow, zero variance, underflowing weights."""
    from benchmarks.suites import _reliability_runs as R
    from jaxabs import glide
    from jaxabs import pimachine as pm

    def overflow():
        v, a, th = R.physics_arrays()
        tr = pm.Trace({k: x * 1e20 for k, x in v.items()}, a, th * 1e20)
        return pm.induce(tr, R.induce_spec(), key=jax.random.key(0), config=R.induce_config(),
                         max_iterations=3)

    def overflow_ok(res):
        params = [x for s in res.best for p in s.program.params() for x in p.value]
        return (not res.matched and not np.isnan(res.loss)
                and not any(np.isnan(s.loss) for s in res.best) and np.all(np.isfinite(params)))

    def segs(fix, **kw):
        return glide.infer_segments(fix, R.PLANS[:1], key=jax.random.key(0), num_samples=200,
                                    bucket=32, method="is", **{**R.RATES, **kw})

    def seg_ok(seg):
        return (float(seg.ess) >= 1.0 and bool(np.all(np.isfinite(np.asarray(seg.log_evidence))))
                and bool(np.all(np.isfinite(np.asarray(seg.mean_cuts))))
                and int(seg.cuts[-1]) == 30)

    show_seg = lambda s: (f"cuts {np.asarray(s.cuts).tolist()}, ESS {float(s.ess):.3g}, "  # noqa: E731
                          f"log Z {np.asarray(s.log_evidence).ravel()[0]:.4g}")
    def unused_action():
        spec = dataclasses.replace(R.induce_spec(), actions={"accel": 1, "brake": 1})
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            pm.induce(R.physics_trace(), spec, key=jax.random.key(0), config=R.induce_config(),
                      max_iterations=1)
        return [str(w.message) for w in caught]

    return [
        Case("pm.induce", "Spec names an action the trace lacks", None,
             "UserWarning naming 'brake' (it can never match)", unused_action,
             check=lambda ws: any("['brake'] never occur in the trace" in w for w in ws),
             show=lambda ws: "; ".join(w for w in ws if "never occur" in w)[:110]),
        Case("numerical", "pm.induce: trace values 1e20 (float32 overflow)", None,
             "no NaN, diverged candidates dropped, loss reported as inf, not matched",
             overflow, check=overflow_ok,
             show=lambda r: f"{r.program}: L={r.loss}, matched={r.matched}"),
        Case("numerical", "glide.infer_segments (IS): rates 1e7 (weights underflow)", None,
             "ESS >= 1, finite log-evidence and cuts",
             lambda: segs(R.segment_fixations(), lambda_m=1e7, lambda_s=1e7), check=seg_ok,
             show=show_seg),
        Case("numerical", "glide.infer_segments (IS): all fixations identical", None,
             "zero-variance segments: ESS >= 1, finite log-evidence and cuts",
             lambda: segs(np.repeat(R.segment_fixations()[:1], 30, 0)), check=seg_ok,
             show=show_seg),
        Case("numerical", "glide.fit_diagonal_normal: identical points", None,
             "covariance floored at min_var (positive definite)",
             lambda: glide.fit_diagonal_normal(np.ones((5, 2))),
             check=lambda r: bool(np.all(np.isfinite(r[1])) and np.all(np.linalg.eigvalsh(r[1])
                                                                       > 0)),
             show=lambda r: f"mean {r[0].tolist()}, var {np.diag(r[1]).tolist()}"),
    ]


# ----------------------------------------------------------------------------- issue 24
# The hostile classes of issue 24 in the perceptor, infer and host-program entry points
# (this module's scope). The pimachine and GLIDE cases of the same classes are added with
# their fixes by the helpers of those subpackages; they are listed in `PENDING_ELSEWHERE`.
PENDING_ELSEWHERE: tuple[str, ...] = ()  # the pi-machine's are `pimachine_hostile_cases`


class _Bandit:
    """A one-step Brax-protocol env with a constant observation; reward `bad` if given."""

    observation_size = 2
    action_size = 1
    backend = "jax"

    def __init__(self, bad=None):
        self.bad = bad

    def reset(self, rng):
        from brax.envs.base import State
        z = jnp.zeros((), jnp.float32)
        return State(None, jnp.ones((2,), jnp.float32), z, z, {}, {})

    def step(self, state, action):
        reward = -jnp.sum((action - 1.0) ** 2)
        if self.bad is not None:
            reward = reward * 0 + self.bad
        return state.replace(reward=reward, done=jnp.ones((), jnp.float32))


def _free_network():
    """A perceptor network whose head and baseline are free parameters (compiles fast)."""
    import flax.linen as nn

    class Free(nn.Module):
        @nn.compact
        def __call__(self, obs):
            head = self.param("head", lambda k: jnp.zeros((2,), jnp.float32))
            b = self.param("b", lambda k: jnp.zeros((), jnp.float32))
            n = obs.shape[0]
            return jnp.broadcast_to(head, (n, 2)), jnp.broadcast_to(b, (n,))

    return Free()


def _nan_model(bad):
    def model():
        import numpyro
        import numpyro.distributions as dist
        theta = numpyro.sample("theta", dist.Uniform(0.0, 1.0))
        numpyro.factor("f", jnp.where(theta > 0.75, bad, 0.0))

    return model


def _diverging_train():
    from jaxabs import perceptor as pc
    cfg = pc.TrainConfig(iterations=2, num_episodes=4, episode_length=1, hidden=8,
                         chunk_size=1, verbose=False)
    return pc.train(_Bandit(bad=jnp.nan), None, symbols=pc.GaussianSymbols(1),
                    key=jax.random.key(0), config=cfg, network=_free_network())


def _host_jit(fn, shape=(1,), dtype=jnp.float32):
    import jaxabs
    prog = jaxabs.host_program(fn, shape, dtype)
    with jaxabs.host_program_errors():
        return jax.block_until_ready(jax.jit(prog)(jnp.zeros((2, 1))))


def hostile_cases() -> list[Case]:
    """Issue 24's classes (silent, deep, late, raw, lenient) in this scope's entry points."""
    import jaxabs
    from jaxabs import infer
    from jaxabs import perceptor as pc

    imp = lambda **kw: infer.Importance(infer.coin_flip_model, **kw)  # noqa: E731
    key = jax.random.key(0)
    keys = jax.random.split(key, 3)
    hp = lambda shape: (lambda: jaxabs.host_program(lambda s: s, shape))  # noqa: E731

    def masked():
        return infer.Importance(_nan_model(jnp.nan), num_samples=256, nonfinite="mask").run(key)

    return [
        # silent wrong results -> a clear error or a documented, reported meaning
        Case("infer.Importance", "one NaN log-weight", ValueError,
             r"Importance\.run: \d+ of 64 log-weights are NaN or \+inf",
             lambda: infer.Importance(_nan_model(jnp.nan), num_samples=64).run(key), cls=SILENT),
        Case("infer.Importance", "+inf log-weights", ValueError, r"NaN or \+inf",
             lambda: infer.Importance(_nan_model(jnp.inf), num_samples=64).run(key), cls=SILENT),
        Case("infer.Importance", "NaN log-weights, nonfinite='mask'", None,
             "masked samples counted, finite ESS and log Z", masked, cls=SILENT,
             check=lambda r: int(r.num_masked) > 0 and np.isfinite(float(r.ess))
             and np.isfinite(float(r.log_evidence)),
             show=lambda r: f"{int(r.num_masked)} masked, ESS {float(r.ess):.4g}"),
        Case("infer.weight_stats", "a NaN log-weight", ValueError,
             r"must not hold NaN or \+inf .*got 1 of 2",
             lambda: infer.weight_stats(jnp.array([0.0, jnp.nan])), cls=SILENT),
        Case("infer.Importance", "a batch of keys", ValueError,
             r"`key` must be one PRNG key, not a batch", lambda: imp(num_samples=8).run(keys, 1.0),
             cls=SILENT),
        Case("infer.Importance", "complex data", TypeError,
             r"`args\[0\]` must be real \(complex data is never truncated",
             lambda: imp(num_samples=8).run(key, np.complex64(1.0)), cls=SILENT),
        Case("pc.train", "loss turns NaN", ValueError,
             r"train: training diverged: the loss became nan in iteration 1", _diverging_train,
             cls=SILENT),
        Case("pc.train", "a batch of keys", ValueError, r"`key` must be one PRNG key, not a batch",
             lambda: pc.train(_Bandit(), None, symbols=pc.GaussianSymbols(1), key=keys),
             cls=SILENT),
        Case("host_program", "int64 actions beyond int32", jaxabs.HostProgramError,
             r"outside int32's range .*would wrap",
             lambda: _host_jit(lambda s: np.full(s.shape[0], 2**31, np.int64), (), np.int64),
             cls=SILENT),
        Case("host_program", "complex symbols", TypeError, r"`symbols` must be a real array",
             lambda: jaxabs.host_program(lambda s: s, (1,))(jnp.ones((2, 1), jnp.complex64)),
             cls=SILENT),
        Case("host_program", "zero-width symbols [0, 1]", ValueError, r"zero-width axes",
             lambda: jaxabs.host_program(lambda s: s, (1,))(jnp.ones((0, 1))), cls=SILENT),
        # crashes deep inside -> an error at the boundary
        Case("infer.Importance", "a str model argument", TypeError,
             r"`args\[0\]` must be an array, a number or None",
             lambda: imp(num_samples=8).run(key, "1.0"), cls=DEEP),
        Case("host_program", "program returns a ragged list", jaxabs.HostProgramError,
             r"returned list, which is not an array",
             lambda: _host_jit(lambda s: [[1.0], [1.0, 2.0]]), cls=DEEP),
        Case("pc.envs.Pong", "config.ball_speed NaN", ValueError,
             r"`config.ball_speed` must be a finite real number",
             lambda: pc.envs.Pong(pc.envs.PongConfig(ball_speed=float("nan"))), cls=DEEP),
        # raw errors naming nothing -> the function, the argument, what was expected
        Case("infer.Importance", "num_samples '100'", TypeError,
             r"Importance: `num_samples` must be an int, got str '100'",
             lambda: imp(num_samples="100"), cls=RAW),
        Case("host_program", "HostProgramError under jit", jaxabs.HostProgramError,
             r"'_boom' raised KeyError",
             lambda: _host_jit(_boom), cls=RAW),
        Case("pc.TrainConfig", "learning_rate '1e-3'", TypeError,
             r"`learning_rate` must be a real number, got str",
             lambda: pc.TrainConfig(learning_rate="1e-3"), cls=RAW),
        Case("pc.PPOConfig", "learning_rate 'x'", TypeError,
             r"PPOConfig: `learning_rate` must be a real number",
             lambda: pc.PPOConfig(learning_rate="x"), cls=RAW),
        Case("host_program", "timeout '1'", TypeError, r"`timeout` must be a real number",
             lambda: jaxabs.host_program(lambda s: s, (1,), timeout="1"), cls=RAW),
        Case("pc.envs.GridWorld", "pick_prob '0.5'", TypeError,
             r"`pick_prob` must be a real number, got str",
             lambda: pc.envs.GridWorld(pick_prob="0.5"), cls=RAW),
        # lenient conversions -> refused
        Case("host_program", "action_shape '3'", TypeError,
             r"`action_shape` must be a shape tuple of ints", hp("3"), cls=LENIENT),
        Case("host_program", "action_shape (1.7,)", TypeError,
             r"`action_shape\[0\]` must be an int \(a float is never truncated", hp((1.7,)),
             cls=LENIENT),
        Case("host_program", "action_shape (-1,)", ValueError,
             r"`action_shape\[0\]` must be an int >= 0", hp((-1,)), cls=LENIENT),
        Case("infer.Importance", "num_samples 2.7", TypeError,
             r"`num_samples` must be an int \(a float is never truncated",
             lambda: imp(num_samples=2.7), cls=LENIENT),
        Case("infer.Importance", "num_samples True", TypeError,
             r"`num_samples` must be an int, not a bool", lambda: imp(num_samples=True),
             cls=LENIENT),
        Case("pc.TrainConfig", "iterations 2.0", TypeError,
             r"`iterations` must be an int \(a float", lambda: pc.TrainConfig(iterations=2.0),
             cls=LENIENT),
        Case("pc.GaussianSymbols", "dim True", ValueError, r"`dim` must be a positive int",
             lambda: pc.GaussianSymbols(True), cls=LENIENT),
        Case("pc.CategoricalSymbols", "sizes '3'", TypeError,
             r"`sizes` must be an int or a tuple of ints", lambda: pc.CategoricalSymbols("3"),
             cls=LENIENT),
    ]


def _boom(s):
    raise KeyError("no such symbol")


def subpackage_cases() -> list[Case]:
    """All bad-input and numerical cases of pimachine, perceptor, glide and infer."""
    from benchmarks.suites._reliability_recordings import recording_cases

    return (pimachine_cases() + pimachine_hostile_cases() + perceptor_cases() + glide_cases()
            + infer_cases() + numerical_cases() + hostile_cases() + recording_cases(Case))
