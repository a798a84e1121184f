"""Parser, printer and type checker of the pi-machine DSL."""

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from jaxabs import pimachine as pm

VARS = ["x", "v", "cube-1-loc", "cube-2-loc"]
nums = st.floats(-1e4, 1e4, allow_nan=False, allow_infinity=False, width=32)


def exprs(depth=3):
    leaf = st.one_of(st.sampled_from(VARS).map(pm.Var),
                     st.lists(nums, min_size=1, max_size=3).map(lambda v: pm.Param(tuple(v))))
    if depth == 0:
        return leaf
    sub = exprs(depth - 1)
    call = st.tuples(st.sampled_from(["+", "-", "*"]), sub, sub).map(
        lambda t: pm.Call(t[0], (t[1], t[2])))
    return st.one_of(leaf, call)


programs = st.one_of(
    st.tuples(st.sampled_from(["accel", "move"]), exprs()).map(
        lambda t: pm.Program(pm.Action(t[0], t[1]))),
    st.lists(st.tuples(st.sampled_from(["pick", "place"]), exprs(2)), min_size=0, max_size=4)
    .map(lambda ss: pm.Program(pm.Do(tuple(pm.Action(a, e) for a, e in ss)))),
)


@settings(max_examples=150, deadline=None)
@given(programs)
def test_round_trip(program):
    text = str(program)
    again = pm.parse(text)
    assert again == program
    assert str(again) == text


def test_examples_and_let():
    src = "(accel (+ (* -4.0 x) (* -0.3 v)))"
    assert str(pm.parse(src)) == src
    src2 = "(do (pick cube-5-loc) (place (+ cube-4-loc [-0.05 1.17])))"
    assert str(pm.parse(src2)) == src2
    src3 = "(let [p [-0.05 1.17]] (do (place (+ a p)) (place (+ b p))))"
    prog = pm.parse(src3)
    assert str(prog) == src3
    assert prog.num_params == 1 and prog.num_variables == 2 and prog.depth == 1
    assert prog.complexity() == 10 + 5 + 2
    assert pm.parse(src).complexity() == 10 * 2 + 5 * 2 + 2
    # whitespace and number formats are normalised
    assert str(pm.parse("( accel  (* 1e1   x) )")) == "(accel (* 10.0 x))"


@pytest.mark.parametrize("text, fragment", [
    ("(accel (+ x v)", "unclosed"),
    ("(accel (+ x v) v)", "takes one argument"),
    ("(accel (foo x v))", "unknown function 'foo'"),
    ("(accel (+ x v w))", "takes 2 arguments"),
    ("(accel [1 x])", "vector literals hold numbers only"),
    ("(accel x))", "after the end"),
    ("", "empty program"),
    ("x", "a program must be"),
    ("(accel (do x))", "only allowed at the top"),
    ("(let [p x] (accel p))", "needs a number"),
])
def test_parse_errors(text, fragment):
    with pytest.raises(pm.ParseError, match="position") as e:
        pm.parse(text)
    assert fragment in str(e.value)


def test_parse_never_evaluates():
    # code-looking text is only ever tokens: unknown heads are errors, atoms are symbols
    with pytest.raises(pm.ParseError, match=r"^unknown function '__import__' \(known: .*\) at "
                                            r"line 1, column 9 \(position 8\)"):
        pm.parse("(accel (__import__ 'os'))")
    p = pm.parse("(accel (+ os.system x))")
    assert p.root.arg.args[0] == pm.Var("os.system")


def test_type_errors_point_at_subexpression():
    dims = {"x": 1, "loc": 2}
    pm.parse("(place (+ loc (* 2.0 loc)))").check(dims, {"place": 2})
    with pytest.raises(pm.ProgramTypeError, match=r"in `\(\+ x \[1.0 2.0\]\)`") as e:
        pm.parse("(place (* 3.0 (+ x [1 2])))").check(dims, {"place": 2})
    assert "`x` has dimension 1" in str(e.value) and "`[1.0 2.0]` has dimension 2" in str(e.value)
    with pytest.raises(pm.ProgramTypeError, match="takes a parameter of dimension 1"):
        pm.parse("(accel loc)").check(dims, {"accel": 1})
    with pytest.raises(pm.ProgramTypeError, match="unknown variable `y`"):
        pm.parse("(accel y)").check(dims, {"accel": 1})
    with pytest.raises(pm.ProgramTypeError, match="unknown action `jump`"):
        pm.parse("(jump x)").check(dims, {"accel": 1})
    with pytest.raises(pm.ProgramTypeError, match="not allowed"):
        pm.parse("(accel (- x x))").check(dims, {"accel": 1}, functions=("+",))
    assert isinstance(pm.ProgramTypeError("m"), TypeError)


def test_rounded_and_program_validation():
    p = pm.parse("(accel (* -3.98765 x))").rounded(3)
    assert str(p) == "(accel (* -3.99 x))"
    with pytest.raises(TypeError, match="root"):
        pm.Program(pm.Var("x"))
    with pytest.raises(ValueError, match="two values"):
        pm.Program(pm.Do((pm.Action("a", pm.Param((1.0,), "p")),
                          pm.Action("a", pm.Param((2.0,), "p")))))
