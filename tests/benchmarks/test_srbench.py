"""SRBench problem generation: the safe formula parser, numeric evaluation, exact recovery."""

import json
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
    judge,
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
    assert exact_recovery(sympy.Float(0.1601) * h * w, truth, ranges)    # x constant (SRBench)
    assert not exact_recovery(0.159 * h * w + 1e-2 * h, truth, ranges)
    assert not exact_recovery(h * w ** sympy.Float(1.01), truth, ranges)   # 3 s.f. differ
    assert not exact_recovery(None, truth, ranges)
    # split constants are merged before rounding; sin(theta) vs theta is not exact
    th, r = sympy.symbols("theta r", real=True)
    t2 = parse_formula("r*sin(theta)", ["r", "theta"])
    assert exact_recovery(0.25 * r * (4.0 * sympy.sin(th)), t2, {"r": (1, 5), "theta": (0, 5)})
    assert not exact_recovery(r * th, t2, {"r": (1, 5), "theta": (0, 5)})
    assert round_floats(sympy.Float(3.14159) * x + x ** 2) == sympy.Float(3.14) * x + x ** 2
    assert model_size(parse_formula("x*sin(x)", ["x"])) == 4


I_10_7 = ("m_0/sqrt(1-v**2/c**2)", {"m_0": (1, 5), "v": (1, 2), "c": (3, 10)})
III_15_12 = ("2*U*(1-cos(k*d))", {"U": (1, 5), "k": (1, 5), "d": (1, 5)})


@pytest.mark.parametrize("problem, model", [
    (I_10_7, "m_0*c/sqrt(c**2 - v**2)"),            # needs c, v positive (no Abs)
    (I_10_7, "2.5 + 0.99999*m_0/sqrt(1.0 - 1.0*v**2/c**2)"),
    (III_15_12, "4.0*U*sin(0.5*k*d)**2"),             # decimal constant inside the sine
    (III_15_12, "3.99999*U*sin(0.500001*d*k)**2 + 1.5"),
    (III_15_12, "4*U*sin(k*d/2)**2"),
])
def test_judge_accepts_equivalent_forms(problem, model):
    """The two false negatives of issue 25 and variants: the verdict is symbolic."""
    formula, ranges = problem
    truth = parse_formula(formula, list(ranges))
    assert judge(parse_formula(model, list(ranges)), truth, ranges) == "symbolic"


@pytest.mark.parametrize("problem, model", [
    (I_10_7, "m_0 + m_0*v/c**2"),                    # the wrong law pm.regress once matched
    (I_10_7, "m_0*(1 + v**2/(2*c**2))"),              # the Taylor expansion
    (I_10_7, "m_0/sqrt(1 - v**2.1/c**2)"),
    (I_10_7, "m_0*c/sqrt(c**2 + v**2)"),
    (III_15_12, "4*U*sin(0.51*k*d)**2"),
    (III_15_12, "2*U*(1 - cos(k*d)) + 0.01*U"),
    (III_15_12, "U*k*d"),
])
def test_judge_rejects_wrong_laws(problem, model):
    formula, ranges = problem
    truth = parse_formula(formula, list(ranges))
    assert judge(parse_formula(model, list(ranges)), truth, ranges) == "no"
    assert not exact_recovery(parse_formula(model, list(ranges)), truth, ranges)


def test_judge_signs_follow_ranges():
    """sqrt(x**2) is x only where x > 0; a range across 0 keeps the Abs (not exact)."""
    pos = {"x": (1.0, 3.0)}
    both = {"x": (-3.0, 3.0)}
    neg = {"x": (-3.0, -1.0)}
    model = parse_formula("sqrt(x**2)", ["x"])
    assert judge(model, parse_formula("x", ["x"]), pos) == "symbolic"
    assert judge(model, parse_formula("x", ["x"]), both) == "no"
    assert judge(model, parse_formula("-x", ["x"]), neg) == "symbolic"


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


def _settings(**over):
    from benchmarks._settings import resolve
    from benchmarks.suites.pimachine_srbench import SETTINGS
    return resolve("pimachine-srbench", SETTINGS, quick=False,
                   overrides=[(k, str(v)) for k, v in over.items()])


@pytest.mark.skipif(not CSV.exists(), reason="FeynmanEquations.csv not available")
def test_suite_settings_select_problems_and_methods():
    from benchmarks.suites.pimachine_srbench import _slice
    s = _slice(_settings(problems="I.18.14,vdp_x", methods="pimachine,pyoperon",
                         noises="0,0.01", seeds=2, budget=5))
    assert s["feynman"] == ("I.18.14",) and s["strogatz"] == (("vdp", 0),)
    assert s["methods"] == ("pi-machine", "pyoperon")
    assert s["noises"] == (0.0, 0.01) and s["seeds"] == (0, 1) and s["budget"] == 5.0
    full = _slice(_settings())
    assert len(full["feynman"]) == 100 and len(full["strogatz"]) == 14
    assert full["noises"] == (0.0, 1e-3, 1e-2) and len(full["seeds"]) == 10
    assert "III.15.12" in full["feynman"] and full["feynman"][0] == "I.6.2a"
    assert _slice(_settings(problems="feynman15,I.10.7"))["feynman"][-1] == "I.10.7"
    with pytest.raises(ValueError, match="'problems' names unknown problems \\['I.99.9'\\]"):
        _slice(_settings(problems="I.99.9"))
    with pytest.raises(ValueError, match="'methods' has unknown methods \\['eureqa'\\]"):
        _slice(_settings(methods="eureqa"))
    with pytest.raises(ValueError, match="'noises' must be"):
        _slice(_settings(noises="0,big"))
    with pytest.raises(ValueError, match="has no setting 'budgt'"):
        _settings(budgt=3)


def test_suite_reads_no_environment_variables():
    import benchmarks.suites.pimachine_srbench as sr
    import benchmarks.suites.pimachine_throughput as th
    for mod in (sr, th):
        text = Path(mod.__file__).read_text()
        assert "environ" not in text and "getenv" not in text, mod.__name__


def test_results_jsonl_resumes(tmp_path):
    """Rows are keyed by (problem, noise, seed, method, budget); a torn last line is skipped."""
    from benchmarks.suites.pimachine_srbench import _load_rows
    p = tmp_path / "r.jsonl"
    row = dict(problem="I.12.1", noise=0.0, seed=0, method="pyoperon", budget=2.0, exact=True)
    p.write_text("\n".join([json.dumps(row), json.dumps(dict(row, budget=5.0, exact=False)),
                            '{"problem": "I.1']))
    rows = _load_rows(p)
    assert set(rows) == {("I.12.1", 0.0, 0, "pyoperon", 2.0), ("I.12.1", 0.0, 0, "pyoperon", 5.0)}
    assert rows[("I.12.1", 0.0, 0, "pyoperon", 2.0)]["exact"] is True
    assert _load_rows(tmp_path / "missing.jsonl") == {}


def test_judge_out_of_time_is_numeric_not_no(monkeypatch):
    """simplify cut by the time limit (even where sympy swallows the TimeoutError) leaves
    the numeric verdict; it never turns a numerically exact model into "no"."""
    import benchmarks.suites._srbench as sr
    formula, ranges = I_10_7
    truth = parse_formula(formula, list(ranges))
    model = parse_formula("m_0*c/sqrt(c**2 - v**2)", list(ranges))
    monkeypatch.setattr(sr, "SIMPLIFY_SECONDS", 1e-4)
    assert judge(model, truth, ranges) == "numeric"
    assert judge(parse_formula("m_0 + m_0*v/c**2", list(ranges)), truth, ranges) == "no"
