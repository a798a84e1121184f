"""Bad input to the subpackages' public entry points raises a precise, named error (issue 9).

The cases live in `benchmarks/suites/_reliability_cases.py` so the `reliability` suite prints
the same table; here each must pass, and the checks must accept every shipped env.
"""

import copy

import jax
import numpy as np
import pytest

from benchmarks.suites import _reliability_runs as _runs
from benchmarks.suites import reliability
from benchmarks.suites._reliability_cases import subpackage_cases
from jaxabs import glide
from jaxabs import perceptor as pc
from jaxabs import pimachine as pm
from jaxabs.perceptor._checks import check_env, check_program


@pytest.mark.parametrize("case", subpackage_cases(), ids=lambda c: f"{c.area}:{c.name}")
def test_case_passes(case):
    row = reliability.run_case(case)
    assert row["pass"] == "PASS", row


def test_wrong_exception_type_fails():
    case = reliability.Case("x", "wrong type", TypeError, "boom",
                            lambda: (_ for _ in ()).throw(ValueError("boom")))
    assert reliability.run_case(case)["pass"] == "FAIL"


def test_failed_value_check_fails():
    case = reliability.Case("x", "bad value", None, "is 1", lambda: 2, check=lambda r: r == 1)
    row = reliability.run_case(case)
    assert row["pass"] == "FAIL" and "returned 2" in row["observed"]


def test_parse_error_line_column_and_caret():
    text = "(accel\n  (+ x\n     (bar 1.0)))"
    with pytest.raises(pm.ParseError) as e:
        pm.parse(text)
    err = e.value
    assert (err.line, err.column) == (3, 7)
    assert text.splitlines()[err.line - 1][err.column - 1:].startswith("bar")
    last = str(err).splitlines()
    assert last[-2].strip() == "(bar 1.0)))" and last[-1].index("^") == last[-2].index("b")


def test_inputs_are_not_mutated(key):
    variables, actions, thetas = _runs.physics_arrays()
    before = copy.deepcopy((variables, actions, thetas))
    tr = pm.Trace(variables, actions, thetas)
    spec = _runs.induce_spec()  # the determinism tests' settings: one compile for both
    pm.execute(pm.parse("(accel (* -4.0 x))"), tr, spec)
    pm.induce(tr, spec, key=key, config=_runs.induce_config(), max_iterations=2)
    after = (variables, actions, thetas)
    assert list(after[0]) == list(before[0]) and after[1] == before[1]
    for a, b in zip([*after[0].values(), after[2]], [*before[0].values(), before[2]],
                    strict=True):
        np.testing.assert_array_equal(a, b)


def test_glide_inputs_are_not_mutated(key):
    fix = _runs.segment_fixations()
    plans = [list(p) for p in _runs.PLANS[:1]]
    before = (fix.copy(), copy.deepcopy(plans))
    seg = glide.infer_segments(fix, plans, key=key, num_samples=200, bucket=32, method="is",
                               **_runs.RATES)
    glide.localise(fix, seg)
    np.testing.assert_array_equal(fix, before[0])
    assert plans == before[1]


@pytest.mark.parametrize("make_env, program, symbols", [
    (pc.envs.CartPoleTwin, pc.programs.lqr_jax, lambda: pc.GaussianSymbols(4)),
    (pc.envs.CartPoleTwin, pc.programs.lqr, lambda: pc.GaussianSymbols(4)),
    (pc.envs.CartPoleTwin, pc.programs.identity, lambda: pc.CategoricalSymbols((2,))),
    (pc.envs.GridWorld, pc.programs.identity, lambda: pc.CategoricalSymbols((4,))),
], ids=["twin-lqr_jax", "twin-host-lqr", "twin-identity", "gridworld-identity"])
def test_checks_accept_shipped_envs(make_env, program, symbols):
    env = make_env()
    state = check_env(env)
    assert tuple(state.obs.shape) == tuple(env.observation_size)
    check_program(env, program(), symbols(), num_episodes=3)


def test_check_program_does_not_call_a_host_program():
    calls = []

    def fn(s):
        calls.append(s.shape)
        return np.zeros((s.shape[0], 1), np.int32)

    prog = pc.host_program(fn, (1,), np.int32)
    check_program(pc.envs.CartPoleTwin(), prog, pc.GaussianSymbols(4), num_episodes=2)
    assert calls == []
    assert jax.eval_shape(prog, jax.ShapeDtypeStruct((2, 4), np.float32)).shape == (2, 1)
