"""Property-based tests (hypothesis) of the parser, the interpreter and trace validation.

Beyond `tests/pimachine`: arbitrary symbol names and `let`-bound shared parameters in the
round trip, whitespace and layout independence, fuzzed text (parse either succeeds or raises
`ParseError` pointing at a real position, never another exception), sequence-mode tapes and
the public `pm.execute` against a recursive reference evaluator, and `pm.Trace` accepting
exactly the consistent inputs without touching them.
"""

import copy
import re

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from jaxabs import pimachine as pm
from jaxabs.pimachine._dsl import _NUMBER, KEYWORDS, expr_dim
from jaxabs.pimachine._interpreter import EvalConfig, evaluate, gather_vars, make_trace_arrays
from jaxabs.pimachine._tape import Capacity, Tape, encode, stack_encoded
from tests.pimachine.test_interpreter import _reference  # recursive evaluation, numpy float64

FNS = ("+", "-", "*")
nums = st.floats(-1e3, 1e3, allow_nan=False, allow_infinity=False, width=32)


def _valid_name(s: str) -> bool:
    return not (_NUMBER.fullmatch(s) or s in KEYWORDS or s in pm.FUNCTIONS)


names = st.text(st.sampled_from("abcxyz019-_.?!*<>=é"), min_size=1, max_size=6).filter(
    _valid_name)


# ----------------------------------------------------------------------------- parser
def exprs(var_names, shared, depth):
    """Expressions over `var_names`, with leaves that may be the `let`-bound `shared`."""
    leaves = [st.sampled_from(var_names).map(pm.Var),
              st.lists(nums, min_size=1, max_size=3).map(lambda v: pm.Param(tuple(v)))]
    if shared:
        leaves.append(st.sampled_from(shared))
    leaf = st.one_of(*leaves)
    if depth == 0:
        return leaf
    sub = exprs(var_names, shared, depth - 1)
    return st.one_of(leaf, st.tuples(st.sampled_from(FNS), sub, sub).map(
        lambda t: pm.Call(t[0], (t[1], t[2]))))


@st.composite
def programs(draw):
    var_names = draw(st.lists(names, min_size=1, max_size=3, unique=True))
    bind = draw(st.lists(names.filter(lambda n: n not in var_names), max_size=2, unique=True))
    shared = [pm.Param(tuple(draw(st.lists(nums, min_size=1, max_size=2))), name=n)
              for n in bind]
    acts = draw(st.lists(names, min_size=1, max_size=3, unique=True))
    if draw(st.booleans()):
        return pm.Program(pm.Action(draw(st.sampled_from(acts)),
                                    draw(exprs(var_names, shared, 3))))
    body = draw(st.lists(st.tuples(st.sampled_from(acts), exprs(var_names, shared, 2)),
                         max_size=4))
    return pm.Program(pm.Do(tuple(pm.Action(a, e) for a, e in body)))


@settings(max_examples=80, deadline=None)
@given(programs())
def test_print_parse_round_trip_with_names_and_let(program):
    text = str(program)
    again = pm.parse(text)
    assert again == program
    assert str(again) == text
    assert again.num_params == program.num_params  # a let-bound name stays one slot


_TOKENS = re.compile(r"[()\[\]]|[^\s()\[\]]+")


@settings(max_examples=60, deadline=None)
@given(programs(), st.randoms(use_true_random=False))
def test_layout_does_not_matter(program, rnd):
    tokens = _TOKENS.findall(str(program))
    seps = [rnd.choice([" ", "  ", "\n", "\t", " \n  "]) for _ in tokens]
    # separators are optional next to brackets, required between two atoms
    text = ""
    for i, tok in enumerate(tokens):
        atom_pair = i > 0 and tokens[i - 1] not in "()[]" and tok not in "()[]"
        text += (seps[i] if atom_pair or rnd.random() < 0.5 else "") + tok
    assert pm.parse(text + rnd.choice(["", "\n", "  "])) == program


_FUZZ = st.text(st.sampled_from("()[] \n+-*.0123456789exvdolt"), max_size=40)


@settings(max_examples=150, deadline=None)
@given(st.one_of(_FUZZ, programs().map(str).flatmap(
    lambda s: st.integers(0, len(s)).map(lambda i: s[:i] + s[i + 1:]))))
def test_parse_never_fails_obscurely(text):
    """Any text parses, or raises ParseError whose line/column/caret point inside the text."""
    try:
        program = pm.parse(text)
    except pm.ParseError as e:
        assert 0 <= e.pos <= len(text)
        lines = text.split("\n")
        assert e.line in range(1, len(lines) + 1)
        assert e.column in range(1, len(lines[e.line - 1]) + 2)
        assert sum(len(ln) + 1 for ln in lines[:e.line - 1]) + e.column - 1 == e.pos
        shown, caret = str(e).splitlines()[-2:]
        i = caret.index("^") - 2
        if not shown.startswith("  ..."):  # the whole line: the caret under the column
            assert i == e.column - 1
        # a long line is shown as a window around the position: the caret under that text
        assert shown[2 + i:].startswith(text[e.pos:e.pos + 1].replace("\n", ""))
    except pm.ProgramTypeError:
        raise
    except ValueError as e:  # the only other documented failure: Program-level validation
        assert "shared parameter" in str(e)
    else:
        assert pm.parse(str(program)) == program


# ----------------------------------------------------------------------------- interpreter
DIMS = {"x": 1, "v": 1, "a": 2, "b": 2}
ORDER = list(DIMS)
T = 4


def typed(dim, depth, shared):
    """Well-typed expressions of dimension `dim` (`shared`: let-bound parameters by dim)."""
    leaves = [st.sampled_from([n for n, d in DIMS.items() if d == dim]).map(pm.Var),
              st.lists(st.floats(-2, 2, width=32), min_size=dim, max_size=dim)
              .map(lambda v: pm.Param(tuple(v)))]
    if shared.get(dim) is not None:
        leaves.append(st.just(shared[dim]))
    leaf = st.one_of(*leaves)
    if depth == 0:
        return leaf
    same = st.tuples(st.sampled_from(FNS), typed(dim, depth - 1, shared),
                     typed(dim, depth - 1, shared)).map(lambda t: pm.Call(t[0], t[1:]))
    scale = st.tuples(typed(1, depth - 1, shared), typed(dim, depth - 1, shared)).map(
        lambda t: pm.Call("*", t))
    return st.one_of(leaf, same, scale)


@st.composite
def sequences(draw, max_len=T):
    shared = {1: pm.Param((draw(st.floats(-2, 2, width=32)),), name="p"),
              2: pm.Param(tuple(draw(st.lists(st.floats(-2, 2, width=32), min_size=2,
                                              max_size=2))), name="q")}
    n = draw(st.integers(1, max_len))
    stmts = []
    for _ in range(n):
        dim = draw(st.sampled_from([1, 2]))
        stmts.append(pm.Action(f"act{dim}", draw(typed(dim, 2, shared))))
    return pm.Program(pm.Do(tuple(stmts)))


def _memory(seed, steps=T):
    rng = np.random.default_rng(seed)
    return {n: rng.normal(size=(steps, d)).astype(np.float32) for n, d in DIMS.items()}


SEQ_CAP = Capacity(T, 16, 8, 16, 16, 2)
ACTIONS = {"act1": 1, "act2": 2}
ACT_INDEX = {"act1": 0, "act2": 1}
_EVAL = jax.jit(jax.vmap(evaluate, in_axes=(0, 0, 0, None, None)), static_argnums=4)


@settings(max_examples=5, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.lists(sequences(), min_size=8, max_size=8), st.integers(0, 2 ** 31 - 1))
def test_sequence_tapes_match_reference(progs, seed):
    """Statement k of each `(do ...)` reads memory at step k; one compile for all examples."""
    from jaxabs.pimachine._tape import measure
    assume(all(max(measure(p)[1:]) <= 16 for p in progs))
    variables = _memory(seed)
    trace = pm.Trace(variables, ["act2"] * T, np.zeros((T, 2), np.float32))
    encs = [encode(p, SEQ_CAP, functions=FNS, var_index={n: i for i, n in enumerate(ORDER)},
                   var_dims=DIMS, action_index=ACT_INDEX) for p in progs]
    tape, params, vidx = stack_encoded(encs)
    tr = make_trace_arrays(trace, mode="sequence", K=T, W=2, var_order=ORDER,
                           action_index=ACT_INDEX, d_max=10.0, e_max=1e9)
    vv = jax.vmap(gather_vars, in_axes=(None, 0))(tr.mem, jnp.asarray(vidx))
    cfg = EvalConfig(FNS, SEQ_CAP.S, "sequence", "l2", "sq")
    out = np.asarray(_EVAL(Tape(*map(jnp.asarray, tape)), jnp.asarray(params), vv, tr, cfg).out)
    for b, prog in enumerate(progs):
        for k, stmt in enumerate(prog.statements):
            d = expr_dim(stmt.arg, DIMS, FNS)
            ref = np.broadcast_to(_reference(stmt.arg, {n: v[k] for n, v in variables.items()}),
                                  (d,))
            np.testing.assert_allclose(out[b, k, 0, :d], ref, rtol=2e-4, atol=2e-4,
                                       err_msg=f"{prog} statement {k}")
            np.testing.assert_array_equal(out[b, k, 0, d:], 0.0)
        np.testing.assert_array_equal(out[b, len(prog.statements):], 0.0)


@settings(max_examples=4, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.one_of(typed(2, 2, {}).map(lambda e: pm.Program(pm.Action("act2", e))),
                 sequences(3)), st.integers(0, 2 ** 31 - 1))
def test_public_execute_matches_reference(program, seed):
    variables = _memory(seed)
    trace = pm.Trace(variables, ["act2"] * T, np.zeros((T, 2), np.float32))
    spec = pm.Spec(actions=ACTIONS)
    names_out, thetas = pm.execute(program, trace, spec)
    steps = range(T) if program.mode == "per_step" else range(len(program.statements))
    stmts = [program.root] * T if program.mode == "per_step" else list(program.statements)
    assert names_out == [s.name for s in stmts]
    for t in steps:
        ref = _reference(stmts[t].arg, {n: v[t] for n, v in variables.items()})
        d = ACTIONS[stmts[t].name]
        np.testing.assert_allclose(thetas[t, :d], np.broadcast_to(ref, (d,)), rtol=2e-4,
                                   atol=2e-4, err_msg=str(program))


# ----------------------------------------------------------------------------- traces
@st.composite
def trace_inputs(draw):
    """Trace arguments that are consistent or broken in one random way."""
    t = draw(st.integers(1, 6))
    nvars = draw(st.integers(1, 3))
    variables = {f"m{i}": np.asarray(draw(st.lists(nums, min_size=t * d, max_size=t * d)),
                                     np.float32).reshape(t, d)
                 for i, d in enumerate(draw(st.lists(st.integers(1, 3), min_size=nvars,
                                                     max_size=nvars)))}
    n_act = draw(st.integers(1, t))
    actions = [draw(st.sampled_from(["pick", "place"])) for _ in range(n_act)]
    thetas = np.asarray(draw(st.lists(nums, min_size=2 * n_act, max_size=2 * n_act)),
                        np.float32).reshape(n_act, 2)
    fault = draw(st.sampled_from(["none", "var_length", "theta_rows", "nan", "inf_theta",
                                  "too_many_actions", "var_rank", "no_actions", "bad_name"]))
    if fault == "var_length":
        variables["extra"] = np.zeros((t + 1, 1), np.float32)
    elif fault == "theta_rows":
        thetas = np.zeros((n_act + 1, 2), np.float32)
    elif fault == "nan":
        variables["m0"] = variables["m0"].copy()
        variables["m0"].flat[draw(st.integers(0, variables["m0"].size - 1))] = np.nan
    elif fault == "inf_theta":
        thetas = thetas.copy()
        thetas.flat[0] = -np.inf
    elif fault == "too_many_actions":
        actions = actions + ["pick"] * (t + 1 - n_act)
        thetas = np.zeros((t + 1, 2), np.float32)
    elif fault == "var_rank":
        variables["m0"] = variables["m0"][..., None]
    elif fault == "no_actions":
        actions, thetas = [], np.zeros((0, 2), np.float32)
    elif fault == "bad_name":
        variables["do"] = variables.pop("m0")
    return variables, actions, thetas, fault


@settings(max_examples=200, deadline=None)
@given(trace_inputs())
def test_trace_accepts_exactly_consistent_inputs(args):
    variables, actions, thetas, fault = args
    before = copy.deepcopy((variables, actions, thetas))
    if fault == "none":
        tr = pm.Trace(variables, actions, thetas)
        assert tr.length == len(actions)
        assert tr.var_dims == {n: v.shape[1] for n, v in variables.items()}
        assert tr.thetas.shape == (len(actions), 2) and tr.thetas.dtype == np.float32
        assert tr.d_max() > 0 and np.isfinite(tr.d_max())
    else:
        with pytest.raises((ValueError, TypeError), match=r"^pm\.Trace: `"):
            pm.Trace(variables, actions, thetas)
    assert list(variables) == list(before[0]) and actions == before[1]
    for a, b in zip([*variables.values(), thetas], [*before[0].values(), before[2]],
                    strict=True):
        np.testing.assert_array_equal(a, b)
