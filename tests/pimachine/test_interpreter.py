"""The vmapped tape interpreter against a plain-Python evaluator; gradients; snapping."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from jaxabs import pimachine as pm
from jaxabs.pimachine._interpreter import EvalConfig, evaluate, gather_vars, make_trace_arrays
from jaxabs.pimachine._optimise import OptConfig, optimise, snap, value_and_grads
from jaxabs.pimachine._tape import Capacity, Tape, encode, stack_encoded
from jaxabs.testing import check_jit_vmap

FNS = ("+", "-", "*")
DIMS = {"x": 1, "v": 1, "a": 2, "b": 2}
T = 7


def _reference(node, mem_t):
    """Plain-Python evaluation of an expression at one time step (numpy vectors)."""
    if isinstance(node, pm.Var):
        return np.asarray(mem_t[node.name], np.float64)
    if isinstance(node, pm.Param):
        return np.asarray(node.value, np.float64)
    args = [_reference(a, mem_t) for a in node.args]
    return pm.FUNCTIONS[node.fn].numpy_impl(*args)


def typed_exprs(dim, depth):
    """Random well-typed expressions of a dimension."""
    names = [n for n, d in DIMS.items() if d == dim]
    leaf = st.one_of(st.sampled_from(names).map(pm.Var),
                     st.lists(st.floats(-2, 2, width=32), min_size=dim, max_size=dim)
                     .map(lambda v: pm.Param(tuple(v))))
    if depth == 0:
        return leaf
    same = st.tuples(st.sampled_from(["+", "-", "*"]), typed_exprs(dim, depth - 1),
                     typed_exprs(dim, depth - 1)).map(lambda t: pm.Call(t[0], t[1:]))
    scale = st.tuples(typed_exprs(1, depth - 1), typed_exprs(dim, depth - 1)).map(
        lambda t: pm.Call("*", t))
    return st.one_of(leaf, same, scale)


def _memory(rng):
    return {n: rng.normal(size=(T, d)).astype(np.float32) for n, d in DIMS.items()}


CAP = Capacity(1, 16, 8, 16, 16, 2)
ORDER = list(DIMS)


def _batch(programs, variables, mode="per_step"):
    trace = pm.Trace(variables, ["act"] * T, np.zeros((T, 2), np.float32))
    encs = [encode(p, CAP, functions=FNS, var_index={n: i for i, n in enumerate(ORDER)},
                   var_dims=DIMS, action_index={"act": 0}) for p in programs]
    tape, params, vidx = stack_encoded(encs)
    tr = make_trace_arrays(trace, mode=mode, K=1, W=2, var_order=ORDER,
                           action_index={"act": 0}, d_max=10.0, e_max=0.1)
    return Tape(*map(jnp.asarray, tape)), jnp.asarray(params), jnp.asarray(vidx), tr


_EVAL = jax.jit(jax.vmap(evaluate, in_axes=(0, 0, 0, None, None)), static_argnums=4)


@settings(max_examples=10, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.lists(st.one_of(typed_exprs(1, 3), typed_exprs(2, 3)), min_size=16, max_size=16)
       .filter(lambda es: all(pm.Program(pm.Action("act", e)).size <= 15 for e in es)),
       st.integers(0, 2 ** 31 - 1))
def test_interpreter_matches_reference(exprs, seed):
    rng = np.random.default_rng(seed)
    variables = _memory(rng)
    programs = [pm.Program(pm.Action("act", e)) for e in exprs]
    tape, params, vidx, tr = _batch(programs, variables)
    vv = jax.vmap(gather_vars, in_axes=(None, 0))(tr.mem, vidx)
    out = np.asarray(_EVAL(tape, params, vv, tr, EvalConfig(FNS, CAP.S)).out)
    for b, prog in enumerate(programs):
        d = pm.Program(prog.root).root.arg
        for t in range(T):
            ref = np.broadcast_to(_reference(d, {n: v[t] for n, v in variables.items()}),
                                  (pm._dsl.expr_dim(d, DIMS, FNS),))
            got = out[b, 0, t, :len(ref)]
            np.testing.assert_allclose(got, ref, rtol=2e-4, atol=2e-4, err_msg=str(prog))
            np.testing.assert_array_equal(out[b, 0, t, len(ref):], 0.0)


def test_execute_per_step_and_sequence():
    rng = np.random.default_rng(0)
    variables = _memory(rng)
    trace = pm.Trace(variables, ["act"] * T, np.zeros((T, 2)))
    acts, th = pm.execute(pm.parse("(act (- (* x b) [1 2]))"), trace)
    assert acts == ["act"] * T and th.shape == (T, 2)
    np.testing.assert_allclose(th, variables["x"] * variables["b"] - [1, 2], rtol=1e-5,
                               atol=1e-5)
    acts, th = pm.execute(pm.parse("(do (pick a) (place (+ b [0 1.5])))"), trace)
    assert acts == ["pick", "place"]
    np.testing.assert_allclose(th[0], variables["a"][0], rtol=1e-6)
    np.testing.assert_allclose(th[1], variables["b"][1] + [0, 1.5], rtol=1e-6)
    with pytest.raises(pm.ProgramTypeError, match=r"^`\+` needs arguments of equal dimension: "
                                                  r"`x` has dimension 1, `a` has dimension 2 "
                                                  r"in `\(\+ x a\)`"):
        pm.execute(pm.parse("(act (+ x a))"), trace)


def test_gradients_match_finite_differences():
    rng = np.random.default_rng(1)
    variables = {k: v.astype(np.float64) for k, v in _memory(rng).items()}
    programs = [pm.parse("(act (+ (* 0.7 a) (* -1.3 (- b [0.2 0.4]))))"),
                pm.parse("(act (* (+ x 0.5) (* v [1.0 -2.0])))")]
    trace = pm.Trace(variables, ["act"] * T, rng.normal(size=(T, 2)))
    encs = [encode(p, CAP, functions=FNS, var_index={n: i for i, n in enumerate(ORDER)},
                   var_dims=DIMS, action_index={"act": 0}) for p in programs]
    tape, params, vidx = stack_encoded(encs)
    tr = make_trace_arrays(trace, mode="per_step", K=1, W=2, var_order=ORDER,
                           action_index={"act": 0}, d_max=10.0, e_max=0.1)
    cfg = EvalConfig(FNS, CAP.S, "per_step", "sq", "none")
    tape = Tape(*map(jnp.asarray, tape))
    (loss, (gp, gv)) = value_and_grads(tape, jnp.asarray(params), jnp.asarray(vidx), tr, cfg)
    gp = np.asarray(gp)
    eps = 1e-2
    for b in range(2):
        for j in range(encs[b].needs[3]):
            for w in range(int(encs[b].tape.pdim[j])):
                hi, lo = params.copy(), params.copy()
                hi[b, j, w] += eps
                lo[b, j, w] -= eps
                lh = value_and_grads(tape, jnp.asarray(hi), jnp.asarray(vidx), tr, cfg)[0][b]
                ll = value_and_grads(tape, jnp.asarray(lo), jnp.asarray(vidx), tr, cfg)[0][b]
                fd = (float(lh) - float(ll)) / (2 * eps)
                # Each loss is quadratic in one parameter, so the central difference is exact
                # up to float32 rounding of the two losses: 8 ulps of the loss / (2 eps)
                # (the worst over 5 seeds is 2.8 ulps).
                ulp = float(np.spacing(np.float32(max(abs(float(lh)), abs(float(ll))))))
                np.testing.assert_allclose(gp[b, j, w], fd, rtol=0, atol=8 * ulp / (2 * eps))
        # unused slots get no gradient
        assert np.all(gp[b, encs[b].needs[3]:] == 0)
    assert np.all(np.isfinite(np.asarray(gv)))


def test_evaluate_jit_vmap_invariants(key):
    rng = np.random.default_rng(2)
    prog = pm.parse("(act (+ (* 0.7 a) (- b [0.2 0.4])))")
    trace = pm.Trace(_memory(rng), ["act"] * T, rng.normal(size=(T, 2)))
    tape, params, vidx, tr = _batch([prog], trace.variables)
    tr = tr._replace(target=jnp.asarray(make_trace_arrays(
        trace, mode="per_step", K=1, W=2, var_order=ORDER, action_index={"act": 0},
        d_max=10.0, e_max=0.1).target))
    tape1 = jax.tree_util.tree_map(lambda x: x[0], tape)
    vv = gather_vars(tr.mem, vidx[0])
    cfg = EvalConfig(FNS, CAP.S)

    def fn(p):
        return evaluate(tape1, p, vv, tr, cfg).loss

    args = [(params[0] + 0.1 * jax.random.normal(k, params[0].shape),)
            for k in jax.random.split(key, 3)]
    check_jit_vmap(fn, args)


def test_snap_is_brute_force_nearest_neighbour():
    rng = np.random.default_rng(3)
    mem = rng.normal(size=(2, 5, 4, 2)).astype(np.float32)
    mdim = np.array([1, 2, 2, 1, 2], np.int32)
    vdim = np.array([[2, 1, 2], [1, 2, 0]], np.int32)
    vt = rng.normal(size=(2, 3, 4, 2)).astype(np.float32)
    got = np.asarray(snap(jnp.asarray(vt), jnp.asarray(mem), jnp.asarray(mdim),
                          jnp.asarray(vdim)))
    for k in range(2):
        for v in range(3):
            if vdim[k, v] == 0:
                continue
            cands = [m for m in range(5) if mdim[m] == vdim[k, v]]
            d = [np.sum((vt[k, v] - mem[k, m]) ** 2) for m in cands]
            assert got[k, v] == cands[int(np.argmin(d))]


def test_variable_snapping_switches_to_better_variable():
    t = np.linspace(0, 3, 50)
    x = np.sin(t)
    v = np.sin(t) + 0.4
    trace = pm.Trace({"x": x, "v": v}, ["accel"] * 50, 2.0 * v)
    cap = Capacity(1, 8, 4, 4, 4, 1)
    enc = encode(pm.parse("(accel (* 2.0 x))"), cap, functions=FNS,
                 var_index={"x": 0, "v": 1}, var_dims={"x": 1, "v": 1},
                 action_index={"accel": 0})
    tr = make_trace_arrays(trace, mode="per_step", K=1, W=1, var_order=["x", "v"],
                           action_index={"accel": 0}, d_max=3.0, e_max=0.01)
    tape, params, vidx = stack_encoded([enc, enc])
    new = np.zeros((2, 4), bool)  # the coefficient is (nearly) right: small steps
    cfg = OptConfig(EvalConfig(FNS, cap.S), steps=100, learning_rate=1.0, snap_steps=60,
                    var_lr=0.2)
    res = optimise(Tape(*map(jnp.asarray, tape)), jnp.asarray(params), jnp.asarray(vidx),
                   jnp.asarray(new), tr, cfg)
    assert np.all(np.asarray(res.vidx)[:, 0, 0] == 1)     # snapped from x to v
    assert np.all(np.asarray(res.switches) >= 1)
    assert np.all(np.asarray(res.loss) < 0.5)
    # without the snapping phase the variable stays x and the fit is poor
    cfg0 = OptConfig(EvalConfig(FNS, cap.S), steps=100, learning_rate=1.0, snap_steps=0)
    res0 = optimise(Tape(*map(jnp.asarray, tape)), jnp.asarray(params), jnp.asarray(vidx),
                    jnp.asarray(new), tr, cfg0)
    assert np.all(np.asarray(res0.vidx)[:, 0, 0] == 0)
    assert np.all(np.asarray(res0.loss) > 5 * np.asarray(res.loss))


def test_adagrad_accumulator_resets_when_a_variable_snaps():
    # Two candidates of one program shape: candidate 0 reads x and snaps to v (= x + 0.1, the
    # variable the target 2 v needs) in the first step; candidate 1 reads v already and never
    # switches. AdaGrad (optax.scale_by_rss, accumulator 0.1, eps 1e-7) steps
    #   p_{i+1} = p_i - lr_i * g_i / sqrt(acc_i + g_i^2 + 1e-7),
    # with lr_i = lr * final_lr_factor^(i / steps): lr_0 = 1, lr_1 = 0.25^(1/2) = 0.5.
    # After a switch the accumulator restarts at 0.1 (thesis sec. 5.4.2), so candidate 0's
    # second step divides by sqrt(0.1 + g_1^2) and candidate 1's by sqrt(0.1 + g_0^2 + g_1^2).
    t = np.linspace(0, 3, 20)
    x = np.sin(t)
    trace = pm.Trace({"x": x, "v": x + 0.1}, ["accel"] * 20, 2.0 * (x + 0.1))
    cap = Capacity(1, 8, 4, 4, 4, 1)
    encs = [encode(pm.parse(f"(accel (* 1.5 {name}))"), cap, functions=FNS,
                   var_index={"x": 0, "v": 1}, var_dims={"x": 1, "v": 1},
                   action_index={"accel": 0}) for name in "xv"]
    tr = make_trace_arrays(trace, mode="per_step", K=1, W=1, var_order=["x", "v"],
                           action_index={"accel": 0}, d_max=3.0, e_max=0.01)
    tape, params, vidx = stack_encoded(encs)
    tape = Tape(*map(jnp.asarray, tape))
    new = jnp.ones((2, 4), bool)  # full learning rate
    ecfg = EvalConfig(FNS, cap.S)

    cfg = OptConfig(ecfg, steps=2, learning_rate=1.0, snap_steps=2, var_lr=0.5,
                    final_lr_factor=0.25)
    two = optimise(tape, jnp.asarray(params), jnp.asarray(vidx), new, tr, cfg)  # one compile
    # step 1 by hand: both candidates' parameters from g0, and candidate 0 snaps from x to v
    # (candidate 0 may switch again in step 2: that resets only what step 3 would use)
    assert int(two.switches[0]) >= 1 and int(two.switches[1]) == 0
    g0 = np.asarray(value_and_grads(tape, jnp.asarray(params), jnp.asarray(vidx), tr, ecfg)[1][0])
    p1 = params - g0 / np.sqrt(0.1 + g0**2 + 1e-7)                     # lr_0 = 1
    vidx1 = np.array(vidx)
    vidx1[:, 0, 0] = 1                                                   # both read v
    g1 = np.asarray(value_and_grads(tape, jnp.asarray(p1), jnp.asarray(vidx1), tr, ecfg)[1][0])
    assert np.all(np.abs(g0[:, 0, 0]) > 0.1) and np.all(np.abs(g1[:, 0, 0]) > 0.1)
    acc = np.stack([0.1 + g1[0] ** 2, 0.1 + g0[1] ** 2 + g1[1] ** 2])  # reset / kept
    want_p2 = p1 - 0.5 * g1 / np.sqrt(acc + 1e-7)                        # lr_1 = 0.5
    np.testing.assert_allclose(np.asarray(two.params), want_p2, rtol=1e-5, atol=1e-6)  # ~10 eps
    # a kept accumulator would give candidate 0 a different second step
    kept0 = p1[0] - 0.5 * g1[0] / np.sqrt(0.1 + g0[0] ** 2 + g1[0] ** 2 + 1e-7)
    assert np.abs(kept0 - want_p2[0]).max() > 1e-3
    # eq. 57's gradient norms and the loss are those at the final parameters and variables:
    # ||dL/dp|| over the width, ||dL/dv|| over (time, width), 0 for unused variable slots
    loss2, (gp2, gv2) = value_and_grads(tape, two.params, two.vidx, tr, ecfg)
    np.testing.assert_allclose(np.asarray(two.loss), np.asarray(loss2), rtol=1e-6)
    np.testing.assert_allclose(np.asarray(two.gnorm_p),
                               np.sqrt(np.sum(np.asarray(gp2) ** 2, -1)), rtol=1e-5)
    want_gv = np.sqrt(np.sum(np.asarray(gv2) ** 2, axis=(-1, -2))) * (np.asarray(tape.vdim) > 0)
    np.testing.assert_allclose(np.asarray(two.gnorm_v), want_gv, rtol=1e-5)
    assert np.all(want_gv[:, 0, 0] > 0.1) and np.all(want_gv[:, :, 1:] == 0)


def test_bucket_is_the_next_power_of_two():
    from jaxabs.pimachine._tape import bucket

    assert [bucket(n) for n in (0, 1, 2, 3, 4, 5, 8, 9, 1000)] == [1, 1, 2, 4, 4, 8, 8, 16, 1024]
    assert bucket(3, minimum=16) == 16 and bucket(17, minimum=16) == 32


def test_sequence_mode_loss_and_length_error_by_hand():
    # Observed: pick at a_0, then place at b_1 (T = 2). Candidate 0 is exact; candidate 1 stops
    # after the pick (T' = 1); candidate 2 picks at a_0 + [0, 0.5] (error 0.25 > e_max), so its
    # place never executes. With action_error "sq" and length_error "sq" (eq. 58):
    #   L0 = 0, matched; L1 = 0 + (1 - 2)^2 = 1; L2 = 0.25 + (1 - 2)^2 = 1.25.
    # With length_error "none" the length terms vanish: 0, 0, 0.25.
    rng = np.random.default_rng(5)
    mem = {"a": rng.normal(size=(2, 2)), "b": rng.normal(size=(2, 2))}
    thetas = np.stack([mem["a"][0], mem["b"][1]])
    trace = pm.Trace(mem, ["pick", "place"], thetas)
    cap = Capacity(2, 8, 4, 4, 4, 2)
    acts = {"pick": 0, "place": 1}
    progs = ["(do (pick a) (place b))", "(do (pick a))", "(do (pick (+ a [0 0.5])) (place b))"]
    encs = [encode(pm.parse(p), cap, functions=FNS, var_index={"a": 0, "b": 1},
                   var_dims={"a": 2, "b": 2}, action_index=acts) for p in progs]
    tape, params, vidx = stack_encoded(encs)
    tr = make_trace_arrays(trace, mode="sequence", K=2, W=2, var_order=["a", "b"],
                           action_index=acts, d_max=10.0, e_max=0.1)
    vv = jax.vmap(gather_vars, in_axes=(None, 0))(tr.mem, jnp.asarray(vidx))
    tape = Tape(*map(jnp.asarray, tape))
    for length_error, want in (("sq", [0.0, 1.0, 1.25]), ("none", [0.0, 0.0, 0.25])):
        cfg = EvalConfig(FNS, cap.S, "sequence", "sq", length_error)
        ev = _EVAL(tape, jnp.asarray(params), vv, tr, cfg)
        np.testing.assert_allclose(ev.loss, want, rtol=1e-6, atol=1e-6)  # float32, order 1
        np.testing.assert_array_equal(ev.length, [2.0, 1.0, 1.0])
        np.testing.assert_array_equal(ev.matched, [True, False, False])
