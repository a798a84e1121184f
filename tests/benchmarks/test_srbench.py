"""SRBench problem generation: the safe formula parser, numeric evaluation, exact recovery."""

from pathlib import Path

import numpy as np
import pytest
import sympy

from benchmarks.suites._srbench import (
    FEYNMAN_15,
    STROGATZ,
    exact_recovery,
    feynman_data,
    feynman_problems,
    model_size,
    parse_formula,
    round_floats,
    strogatz_data,
    sympy_numeric,
)

CSV = Path("/work/shared/data/FeynmanEquations.csv")


def test_parse_formula_grammar_and_whitelist():
    x, y = sympy.symbols("x y", real=True)
    assert parse_formula("x*(1+y)**2/2", ["x", "y"]) == x * (1 + y) ** 2 / 2
    assert parse_formula("-x^2 - -y", ["x", "y"]) == -x ** 2 + y
    assert parse_formula("add(mul(x, 2.5), sin(y))", ["x", "y"]) == 2.5 * x + sympy.sin(y)
    assert parse_formula("(h/(2*pi))*x", {"h": y, "x": x}) == y * x / (2 * sympy.pi)
    for bad, msg in [("__import__('os')", "unexpected character"), ("os.system(1)",
                     "unexpected character"), ("eval(x)", "unknown function"),
                     ("z + x", "unknown name 'z'"), ("x +", "more input"), ("(x", "expected")]:
        with pytest.raises(ValueError, match=msg):
            parse_formula(bad, ["x"])


@pytest.mark.skipif(not CSV.exists(), reason="FeynmanEquations.csv not available")
def test_feynman_problems_parse_and_sample():
    probs = feynman_problems(str(CSV))
    assert [p.name for p in probs] == list(FEYNMAN_15)
    p = next(p for p in probs if p.name == "I.43.16")
    assert p.variables == ("mu_drift", "q", "Volt", "d")
    rng = np.random.default_rng(0)
    X, y, yc = feynman_data(p, 50, rng, noise=0.0)
    np.testing.assert_allclose(y, X["mu_drift"] * X["q"] * X["Volt"] / X["d"], rtol=1e-12)
    for (lo, hi), v in zip(p.ranges, p.variables, strict=True):
        assert lo <= X[v].min() and X[v].max() <= hi
    _, yn, _ = feynman_data(p, 2000, np.random.default_rng(1), noise=1e-2)
    Xn, _, ycn = feynman_data(p, 2000, np.random.default_rng(1), noise=0.0)
    rel = np.std(yn - ycn) / np.sqrt(np.mean(ycn ** 2))
    assert 0.8e-2 < rel < 1.2e-2


def test_exact_recovery_criterion():
    h, w, x = sympy.symbols("h omega x", real=True)
    truth = parse_formula("(h/(2*pi))*omega", ["h", "omega"])
    ranges = {"h": (1, 5), "omega": (1, 5)}
    assert exact_recovery(sympy.Float(0.15915) * h * w, truth, ranges)
    assert exact_recovery(sympy.Float(0.15915) * h * w + 3.0, truth, ranges)  # + constant
    assert not exact_recovery(sympy.Float(0.1601) * h * w, truth, ranges)    # 3 s.f. differ
    assert not exact_recovery(0.159 * h * w + 1e-3 * h, truth, ranges)
    assert not exact_recovery(None, truth, ranges)
    # split constants are merged before rounding; sin(theta) vs theta is not exact
    th, r = sympy.symbols("theta r", real=True)
    t2 = parse_formula("r*sin(theta)", ["r", "theta"])
    assert exact_recovery(0.25 * r * (4.0 * sympy.sin(th)), t2, {"r": (1, 5), "theta": (0, 5)})
    assert not exact_recovery(r * th, t2, {"r": (1, 5), "theta": (0, 5)})
    assert round_floats(sympy.Float(3.14159) * x + x ** 2) == sympy.Float(3.14) * x + x ** 2
    assert model_size(parse_formula("x*sin(x)", ["x"])) == 4


def test_sympy_numeric_matches_numpy():
    x, y = sympy.symbols("x y", real=True)
    e = parse_formula("cot(y)*cos(x) + exp(-x)/sqrt(y) - log(y)**3", ["x", "y"])
    d = {"x": np.linspace(0.1, 2, 7), "y": np.linspace(0.5, 2.5, 7)}
    ref = np.cos(d["x"]) / np.tan(d["y"]) + np.exp(-d["x"]) / np.sqrt(d["y"]) - \
        np.log(d["y"]) ** 3
    np.testing.assert_allclose(sympy_numeric(e, d), ref, rtol=1e-12)


def test_strogatz_targets_are_the_trajectory_derivatives():
    s = next(s for s in STROGATZ if s.name == "lv")
    X, targets = strogatz_data(s, np.random.default_rng(0), points=200)
    assert len(targets) == 2 and len(X["x"]) == 800
    # finite differences along the first trajectory equal the targets
    dt = s.t_end / 199
    for var, (yn, yc) in zip(("x", "y"), targets, strict=True):
        np.testing.assert_array_equal(yn, yc)
        fd = (X[var][2:200] - X[var][0:198]) / (2 * dt)
        np.testing.assert_allclose(fd, yc[1:199], atol=2e-2 * np.abs(yc[:200]).max())


def test_suite_problem_and_method_filters(monkeypatch):
    from types import SimpleNamespace

    from benchmarks.suites.pimachine_srbench import _slice
    monkeypatch.setenv("PM_SRBENCH", "medium")
    monkeypatch.setenv("PM_SRBENCH_PROBLEMS", "I.18.14,vdp_x")
    monkeypatch.setenv("PM_SRBENCH_METHODS", "pimachine,pyoperon")
    s = _slice(SimpleNamespace(quick=False))
    assert s["feynman"] == ("I.18.14",) and s["strogatz"] == (("vdp", 0),)
    assert s["methods"] == ("pi-machine", "pyoperon")
    monkeypatch.setenv("PM_SRBENCH_PROBLEMS", "I.99.9")
    with pytest.raises(ValueError, match="PM_SRBENCH_PROBLEMS"):
        _slice(SimpleNamespace(quick=False))
    monkeypatch.delenv("PM_SRBENCH_PROBLEMS")
    monkeypatch.setenv("PM_SRBENCH_METHODS", "eureqa")
    with pytest.raises(ValueError, match="PM_SRBENCH_METHODS"):
        _slice(SimpleNamespace(quick=False))
