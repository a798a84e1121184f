"""A* structure search: known programs on tiny problems, no recompilation, sequences."""

import jax
import numpy as np
import pytest

from jaxabs import pimachine as pm
from jaxabs.pimachine._optimise import trace_count


def _oscillator(k1, k2, T=100, dt=0.01):
    x, v = [1.0], [0.0]
    for _ in range(T - 1):  # semi-implicit Euler, fine steps
        xi, vi = x[-1], v[-1]
        for _ in range(10):
            vi = vi + dt / 10 * (k1 * xi + k2 * vi)
            xi = xi + dt / 10 * vi
        x.append(xi)
        v.append(vi)
    x, v = np.array(x), np.array(v)
    return pm.Trace({"x": x, "v": v}, ["accel"] * T, k1 * x + k2 * v)


SPEC = pm.Spec(actions={"accel": 1}, e_max=1e-3 * 5)


def test_finds_linear_law_and_does_not_recompile(key):
    before = trace_count()
    # T = 99: a trace length no other test uses, so this compile is this test's own
    res = pm.induce(_oscillator(-9.8, 0.0, T=99), SPEC, key=key, max_iterations=10)
    assert res.matched and res.iterations <= 3
    assert str(res.program.rounded(3)) == "(accel (* -9.8 x))"
    first = trace_count() - before
    assert first in (1, 2)  # one compile per tape bucket used
    res2 = pm.induce(_oscillator(-4.0, -0.5), SPEC, key=jax.random.key(1), max_iterations=10)
    assert res2.matched, res2.program
    prog = res2.program.rounded(3)
    assert prog.variables() == ["v", "x"] and prog.num_params == 2
    unit = pm.Trace({"x": np.array([1.0, 0.0]), "v": np.array([0.0, 1.0])}, ["accel"] * 2,
                    np.zeros(2))
    # Coefficients rounded to 3 decimals: within one unit of the last decimal (seeds 1-5: 0 or
    # 0.001 off).
    np.testing.assert_allclose(pm.execute(prog, unit)[1][:, 0], [-4.0, -0.5], rtol=0, atol=1.5e-3)
    # A second search of the same shapes reuses the compiled optimiser
    before2 = trace_count()
    pm.induce(_oscillator(-6.0, -0.2), SPEC, key=jax.random.key(2), max_iterations=10)
    assert trace_count() - before2 <= 1
    # result record
    assert len(res2.history["iteration"]) == res2.iterations
    assert res2.best[0].cost <= res2.best[-1].cost and len(res2.best) <= 3  # k_best default
    acts, th = pm.execute(res2.program, _oscillator(-4.0, -0.5))
    # Within the search's own match tolerance e_max = 5e-3 (worst of seeds 1-5: 1.6e-3).
    np.testing.assert_allclose(th[:, 0], _oscillator(-4.0, -0.5).thetas[:, 0], rtol=0,
                               atol=SPEC.e_max)


def _tower(rng, order, offset, noise=0.005):
    n = len(order)
    pos = {i: np.array([2.0 * i + rng.uniform(-0.3, 0.3), 0.5]) for i in range(1, n + 1)}
    mem, acts, th = [], [], []
    for prev, cube in zip(order[:-1], order[1:], strict=True):
        for a, target in (("pick", pos[cube]), ("place", pos[prev] + offset)):
            mem.append({k: v.copy() for k, v in pos.items()})
            acts.append(a)
            th.append(target + noise * rng.standard_normal(2))
        pos[cube] = th[-1]
    variables = {f"c{i}": np.stack([m[i] for m in mem]) for i in range(1, n + 1)}
    return pm.Trace(variables, acts, np.stack(th))


def test_sequence_mode_induces_relational_program(key):
    rng = np.random.default_rng(0)
    offset = np.array([-0.05, 1.17])
    order = [2, 4, 1, 5, 3]
    trace = _tower(rng, order, offset)
    spec = pm.Spec(actions={"pick": 2, "place": 2}, mode="sequence")
    res = pm.induce(trace, spec, key=key, max_iterations=30)
    assert res.matched
    prog = res.program
    assert [s.name for s in prog.statements] == ["pick", "place"] * 4
    assert [str(s) for s in prog.statements[::2]] == ["(pick c4)", "(pick c1)", "(pick c5)",
                                                      "(pick c3)"]
    # with 4 placements one shared "above" parameter is cheaper than 4 absolute ones (Fig. 43)
    assert prog.num_params == 1
    np.testing.assert_allclose(prog.params()[0].value, offset, atol=0.03)
    # generalisation: a new scene with the same build order
    new = _tower(np.random.default_rng(5), order, offset)
    acts, th = pm.execute(prog, new)
    assert acts == new.actions
    np.testing.assert_allclose(th, new.thetas, atol=0.05)


def test_bad_inputs():
    tr = _oscillator(-1.0, 0.0, T=10)
    with pytest.raises(TypeError, match="trace"):
        pm.induce("x", SPEC, key=jax.random.key(0))
    with pytest.raises(ValueError, match="not in `spec.actions`"):
        pm.induce(tr, pm.Spec(actions={"move": 1}), key=jax.random.key(0))
    with pytest.raises(ValueError, match="max_iterations"):
        pm.induce(tr, SPEC, key=jax.random.key(0), max_iterations=0)
    with pytest.raises(ValueError, match="mode"):
        pm.Spec(actions={"a": 1}, mode="batch")
    with pytest.raises(ValueError, match="unknown function"):
        pm.Spec(actions={"a": 1}, functions=("sinh",))
    with pytest.raises(ValueError, match="must have the same length"):
        pm.Trace({"x": np.zeros(3), "v": np.zeros(4)}, ["a"] * 3, np.zeros(3))
    with pytest.raises(ValueError, match="rows"):
        pm.Trace({"x": np.zeros(3)}, ["a"] * 2, np.zeros(3))


def test_spec_is_the_problem_and_search_config_the_knobs(key):
    """Search knobs live in pm.SearchConfig; every field given is honoured or rejected."""
    with pytest.raises(TypeError, match="restarts"):
        pm.Spec(actions={"accel": 1}, restarts=2)
    with pytest.raises(ValueError, match=r"pm.SearchConfig: `restarts` must be an int >= 1"):
        pm.SearchConfig(restarts=0)
    with pytest.raises(ValueError, match=r"`snap_fraction` must be a real number >= 0.0 and "
                                         r"<= 1.0, got float 1.5"):
        pm.SearchConfig(snap_fraction=1.5)
    cfg = pm.SearchConfig(steps=40, restarts=2, batch_size=16, k_best=1)
    assert cfg.given() == ("restarts", "steps", "batch_size", "k_best")
    full = cfg.resolve("sequence")
    assert (full.steps, full.inherited_lr, full.max_size) == (40, 0.01, 15)
    assert pm.SearchConfig().resolve("per_step").steps == 200
    res = pm.induce(_oscillator(-9.8, 0.0, T=20), SPEC, key=key, config=cfg, max_iterations=3)
    assert len(res.best) == 1 and res.evaluations % 2 == 0  # k_best=1; 2 restarts a child
    # the batched search uses max_size and k_best, and names what it does not use
    tr = pm.Trace({"x": np.linspace(1, 2, 20)}, ["y"] * 20, 2.0 * np.linspace(1, 2, 20))
    spec = pm.Spec(actions={"y": 1})
    with pytest.raises(ValueError, match=r"induce_batched: this search does not use `config` "
                                         r"field\(s\) steps, learning_rate \(it uses max_size, "
                                         r"k_best\)"):
        pm.induce_batched(tr, spec, key=key, search_config=pm.SearchConfig(
            steps=10, learning_rate=1.0))
    res = pm.induce_batched(tr, spec, key=key, max_iterations=2,
                            search_config=pm.SearchConfig(k_best=2, max_size=3))
    assert len(res.best) <= 2 and all(b.program.size <= 3 for b in res.best)
