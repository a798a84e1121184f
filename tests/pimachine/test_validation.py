"""Issue 24 in the pi-machine: bounded trees, printable names, the match rule, content
fingerprints of a search's callables."""

from __future__ import annotations

import os

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxabs import pimachine as pm
from jaxabs.pimachine import _search_ckpt as ckpt
from jaxabs.pimachine._entry import supported_match

T = 8
X = np.linspace(-1.0, 1.0, T, dtype=np.float32)


def _trace(**kw):
    args = dict(variables={"x": X}, actions=["accel"] * T, thetas=-3.0 * X)
    args.update(kw)
    return pm.Trace(**args)


def test_depth_is_bounded_in_parse_and_in_constructed_trees():
    ok = "(accel " + "(sin " * (pm.MAX_DEPTH - 1) + "x" + ")" * pm.MAX_DEPTH
    prog = pm.parse(ok)
    assert prog.depth == pm.MAX_DEPTH - 1
    assert prog.complexity() == 10.0 * (pm.MAX_DEPTH - 1) + 1.0
    assert pm.parse(str(prog)) == prog and hash(pm.parse(str(prog))) == hash(prog)
    with pytest.raises(pm.ParseError, match=r"nested more than pm.MAX_DEPTH = 100 brackets"):
        pm.parse("(accel (sin " + ok[7:] + ")")
    nested_lets = "(let [a 1] " * 200 + "(accel a)" + ")" * 200
    with pytest.raises(pm.ParseError, match="MAX_DEPTH"):
        pm.parse(nested_lets)
    e = pm.Var("x")
    for _ in range(pm.MAX_DEPTH):
        e = pm.Call("sin", (e,))  # nested MAX_DEPTH levels: allowed
    with pytest.raises(ValueError, match=r"Call: the program is nested 101 levels deep"):
        pm.Call("sin", (e,))
    with pytest.raises(ValueError, match=r"Action: the program is nested 101 levels deep"):
        pm.Action("accel", e)
    with pytest.raises(ValueError, match=r"Do: the program is nested 101 levels deep"):
        pm.Do((pm.Action("accel", e.args[0]),))


def test_parse_errors_are_bounded_and_text_length_is_capped():
    with pytest.raises(pm.ParseError) as err:
        pm.parse("(accel (" + "z" * 5000 + " x))")
    assert len(str(err.value)) <= 500 and "unknown function" in str(err.value)
    with pytest.raises(pm.ParseError, match=r"more than pm.MAX_TEXT = 100000"):
        pm.parse(" " * (pm.MAX_TEXT + 1))


@pytest.mark.parametrize("bad", ["a b", "", "do", "let", "1.5", "-2e3", "x\x00", "(x", "x]",
                                 "\u00a0"])
def test_unprintable_names_are_refused_with_the_argument_named(bad):
    with pytest.raises(ValueError, match=r"pm.Trace: `actions\[0\]` must be"):
        _trace(actions=[bad] * T)
    with pytest.raises(ValueError, match=r"pm.Trace: `variables` must be"):
        _trace(variables={bad: X})
    with pytest.raises(ValueError, match=r"pm.Spec: `actions` must be"):
        pm.Spec(actions={bad: 1})


def test_names_that_pass_print_and_parse_back():
    tr = _trace(variables={"cube-5-loc": X, "x'": X, "é": X})
    spec = pm.Spec(actions={"accel": 1})
    prog = pm.Program(pm.Action("accel", pm.Call("+", (pm.Var("cube-5-loc"), pm.Var("é")))))
    assert pm.parse(str(prog)) == prog
    assert sorted(tr.variables) == ["cube-5-loc", "x'", "é"] and spec.actions == {"accel": 1}
    with pytest.raises(ValueError, match=r"pm.Spec: `actions` must be a name that is not "
                       r"reserved, got str 'sin'"):
        pm.Spec(actions={"sin": 1})


def test_supported_match_needs_finite_loss_within_e_max():
    assert supported_match(True, 0.8, 0.1, count=8)          # mean 0.1 <= 0.1
    assert not supported_match(True, 0.9, 0.1, count=8)      # mean 0.1125 > 0.1
    assert not supported_match(False, 0.0, 0.1, count=8)
    assert not supported_match(True, float("nan"), 0.1, count=8)
    assert not supported_match(True, 0.0, float("inf"), count=8)
    assert supported_match(True, 5.0, 0.1)  # sequence: every error was compared by the engine
    assert not supported_match(True, float("inf"), 0.1)


def test_regress_refuses_2d_input_and_batched_keys():
    with pytest.raises(ValueError, match=r"pm.regress: `X\['x'\]` must be an array of rank 1"):
        pm.regress({"x": np.ones((T, 2))}, X, key=jax.random.key(0))
    with pytest.raises(ValueError, match=r"pm.regress: `y` must be an array of rank 1"):
        pm.regress({"x": X}, X[:, None], key=jax.random.key(0))
    with pytest.raises(TypeError, match=r"pm.regress: `X` must be a dict"):
        pm.regress(np.ones((T, 2)), X, key=jax.random.key(0))
    with pytest.raises(ValueError, match=r"induce_batched: `key` must be one PRNG key"):
        pm.regress({"x": X}, X, key=jax.random.split(jax.random.key(0), 2))


def test_checkpoint_dir_checked_before_work(tmp_path):
    f = tmp_path / "file"
    f.write_text("x")
    with pytest.raises(ValueError, match=r"induce: `checkpoint_dir` must be a directory"):
        pm.induce(_trace(), pm.Spec(actions={"accel": 1}), key=jax.random.key(0),
                  max_iterations=1, checkpoint_dir=f)


def _err(scale):
    return lambda th, t, m, d: jnp.where(m, scale * jnp.sqrt(jnp.sum((th - t) ** 2, -1)), d)


def test_fingerprint_tells_lambdas_apart_and_refuses_what_it_cannot_hash():
    tr, key = _trace(), jax.random.key(0)
    fp = [ckpt.fingerprint(tr, pm.Spec(actions={"accel": 1}, action_error=_err(s)), key, 5)
          for s in (1.0, 2.0, 1.0)]
    assert fp[0] != fp[1] and fp[0] == fp[2]  # same qualname, different closure value
    fs = [pm.THESIS_FUNCTIONS.extend(pm.define_function("twice", lambda a, c=c: c * a, 1))
          for c in (2.0, 3.0)]
    fps = [ckpt.fingerprint(tr, pm.Spec(actions={"accel": 1}, functions=f), key, 5) for f in fs]
    assert fps[0] != fps[1]
    with open(os.devnull) as handle:
        def holds_file(th, t, m, d, _h=handle):
            return jnp.where(m, 0.0, d)
        spec = pm.Spec(actions={"accel": 1}, action_error=holds_file)
        with pytest.raises(ValueError, match=r"induce: `checkpoint_dir` cannot be used: .*"
                           r"fingerprinted by content"):
            ckpt.fingerprint(tr, spec, key, 5)


def test_constructed_nodes_refuse_unprintable_names_and_lenient_values():
    with pytest.raises(ValueError, match=r"pm.Var: `name` must be a symbol that prints"):
        pm.Var("a b")
    with pytest.raises(ValueError, match=r"pm.Action: `name` must be a non-empty name"):
        pm.Action("", pm.Var("x"))
    with pytest.raises(TypeError, match=r"pm.Param: `value` must be an array, got str"):
        pm.Param("1.0")
    with pytest.raises(TypeError, match=r"pm.Param: `value` must be a real array \(complex"):
        pm.Param(1 + 2j)
    with pytest.raises(TypeError, match=r"pm.Param: `value` must be a numeric"):
        pm.Param(True)
    with pytest.raises(ValueError, match=r"pm.Param: `value` must be finite in float32"):
        pm.Param(1e39)
    with pytest.raises(pm.ParseError, match=r"symbol 'x\\x00' is not printable at line 1"):
        pm.parse("(accel x\x00)")
    assert pm.Param(np.float32(2.5)).value == (2.5,) and pm.Param([1, 2]).value == (1.0, 2.0)


def test_constructed_calls_and_function_sets_are_checked_at_the_boundary():
    with pytest.raises(TypeError, match=r"pm.Call: `fn` must be a function name"):
        pm.Call(3, ())
    with pytest.raises(TypeError, match=r"pm.Call: `args\[1\]` must be an expression"):
        pm.Call("+", (pm.Var("x"), 2.0))
    with pytest.raises(TypeError, match=r"pm.Action: `arg` must be an expression"):
        pm.Action("accel", "x")
    with pytest.raises(TypeError, match=r"pm.Do: `body` must be a tuple of pm.Action"):
        pm.Do((pm.Var("x"),))
    assert pm.Call("sin", [pm.Var("x")]) == pm.Call("sin", (pm.Var("x"),))  # a list: a tuple
    with pytest.raises(TypeError, match=r"Spec: `functions` must be a pm.FunctionSet"):
        pm.Spec(actions={"accel": 1}, functions=3)
