"""Tests of the host-program bridge (`jaxabs.host_program`)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxabs
from jaxabs.testing import check_jit_vmap


class Recorder:
    """A numpy program that records the shapes it is called with."""

    def __init__(self):
        self.calls = []

    def __call__(self, s):
        self.calls.append(s.shape)
        return (s.sum(axis=-1, keepdims=True) * 2).astype(np.float32)


def test_eager_and_jit_match_numpy():
    rec = Recorder()
    prog = jaxabs.host_program(rec, (1,), jnp.float32)
    x = jnp.arange(12.0).reshape(4, 3)
    expected = np.asarray(x).sum(-1, keepdims=True) * 2
    np.testing.assert_allclose(prog(x), expected)
    np.testing.assert_allclose(jax.jit(prog)(x), expected)
    assert prog.name == "Recorder" and "action_shape=(1,)" in repr(prog)


def test_one_host_call_per_step_for_whole_batch_under_scan_and_vmap():
    rec = Recorder()
    prog = jaxabs.host_program(rec, (1,), jnp.float32)

    def rollout(x0):  # x0 [B, 3]
        def body(x, _):
            a = prog(x)
            return x + 0.1 * a, a[:, 0]

        return jax.lax.scan(body, x0, None, length=5)

    x0 = jnp.ones((3, 8, 3))  # vmapped over 3 seeds of 8 envs
    xs, actions = jax.jit(jax.vmap(rollout))(x0)
    assert actions.shape == (3, 5, 8)
    # 5 steps -> 5 host calls, each with all 3 * 8 = 24 envs flattened into one batch.
    assert rec.calls == [(24, 3)] * 5
    # Same numbers as the unbatched rollout of each seed.
    rec.calls.clear()
    for i in range(3):
        np.testing.assert_allclose(rollout(x0[i])[1], actions[i], rtol=1e-6)


def test_matches_pure_jax_program_jit_vmap_no_recompile():
    K = np.array([[-1.0, -2.25, -30.74, -7.07]], np.float32)
    prog = jaxabs.host_program(lambda s: -(s @ K.T), (1,), jnp.float32, name="lqr")
    keys = jax.random.split(jax.random.key(1), 3)
    args = [(jax.random.normal(k, (5, 4)),) for k in keys]
    check_jit_vmap(prog, args)
    np.testing.assert_allclose(prog(args[0][0]), -(np.asarray(args[0][0]) @ K.T), rtol=1e-6)


def test_no_gradient_flows_into_program():
    prog = jaxabs.host_program(lambda s: s.astype(np.float32), (2,), jnp.float32)
    g = jax.grad(lambda x: (prog(x) * x).sum())(jnp.ones((3, 2)))
    # d/dx [stop_gradient(x) * x] = stop_gradient(x) = 1
    np.testing.assert_allclose(g, np.ones((3, 2)))


def test_integer_actions():
    prog = jaxabs.host_program(lambda s: (s[:, 0] > 0).astype(np.int32), (), jnp.int32, name="bang")
    out = jax.jit(prog)(jnp.array([[1.0], [-1.0]]))
    assert out.dtype == jnp.int32
    np.testing.assert_array_equal(out, [1, 0])


def test_wrong_shape_names_program_and_shapes():
    prog = jaxabs.host_program(
        lambda s: np.zeros((s.shape[0], 3), np.float32), (1,), jnp.float32, name="bad_shape"
    )
    with pytest.raises(jaxabs.HostProgramError,
                       match=r"^host program 'bad_shape' returned actions of shape \(4, 3\), "
                             r"expected \(4, 1\) \(batch 4 x action_shape \(1,\)\)"):
        with jaxabs.host_program_errors():
            jax.block_until_ready(jax.jit(prog)(jnp.zeros((4, 2))))


def test_wrong_dtype_is_an_error_unless_cast_allowed():
    prog = jaxabs.host_program(lambda s: np.zeros((s.shape[0], 1)), (1,), jnp.float32, name="f64")
    with pytest.raises(jaxabs.HostProgramError,
                       match=r"^host program 'f64' returned dtype float64, expected float32 "
                             r"\(return np.asarray\(actions, dtype='float32'\) or pass "
                             r"strict_dtype=False"):
        jax.block_until_ready(prog(jnp.zeros((2, 2))))
    lenient = jaxabs.host_program(
        lambda s: np.ones((s.shape[0], 1)), (1,), jnp.float32, strict_dtype=False
    )
    np.testing.assert_allclose(lenient(jnp.zeros((2, 2))), np.ones((2, 1)))


def test_exception_inside_program_is_reported_with_its_name():
    def broken(s):
        raise KeyError("no such symbol")

    prog = jaxabs.host_program(broken, (1,), jnp.float32)
    with pytest.raises(jaxabs.HostProgramError,
                       match=r"^host program 'broken' raised KeyError: 'no such symbol' \(call 1, "
                             r"symbols of shape \(2, 2\), dtype float32\)"):
        with jaxabs.host_program_errors():
            jax.block_until_ready(jax.jit(prog)(jnp.zeros((2, 2))))
    # Without the context manager JAX's own runtime error carries the same text.
    with pytest.raises(jax.errors.JaxRuntimeError, match=r"HostProgramError: host program "
                                                         r"'broken' raised KeyError.*call 2"):
        jax.block_until_ready(jax.jit(prog)(jnp.zeros((2, 2))))


def test_bad_arguments():
    with pytest.raises(TypeError, match="fn"):
        jaxabs.host_program(3, (1,), jnp.float32)
    with pytest.raises(TypeError, match="action_shape"):
        jaxabs.host_program(lambda s: s, 5, jnp.float32)
    prog = jaxabs.host_program(lambda s: s, (), jnp.float32)
    with pytest.raises(ValueError, match="batch axis"):
        prog(jnp.float32(1.0))


def test_perceptor_reexports_bridge():
    from jaxabs import perceptor as pc

    assert pc.host_program is jaxabs.host_program


def test_nonfinite_actions_are_an_error_naming_the_row():
    def nan_on_negative(s):
        return np.where(s[:, :1] < 0, np.nan, s[:, :1]).astype(np.float32)

    prog = jaxabs.host_program(nan_on_negative, (1,), jnp.float32)
    np.testing.assert_allclose(prog(jnp.ones((2, 2))), np.ones((2, 1)))
    with pytest.raises(jaxabs.HostProgramError,
                       match=r"^host program 'nan_on_negative' returned non-finite actions "
                             r"\(NaN/inf\) for 1 of 3 batch rows \(first: row 2, symbols "
                             r"\[-1.0, 0.0\]\) in call 2; pass allow_nonfinite=True"):
        jax.block_until_ready(prog(jnp.array([[1.0, 0], [2, 0], [-1, 0]])))
    lenient = jaxabs.host_program(nan_on_negative, (1,), jnp.float32, allow_nonfinite=True)
    assert np.isnan(np.asarray(lenient(jnp.array([[-1.0, 0]])))).all()


def test_hanging_program_times_out_with_clear_error():
    import threading

    release = threading.Event()

    def hang(s):
        release.wait(5.0)
        return np.zeros((s.shape[0], 1), np.float32)

    prog = jaxabs.host_program(hang, (1,), jnp.float32, timeout=0.2)
    try:
        with pytest.raises(jaxabs.HostProgramError,
                           match=r"^host program 'hang' did not return within 0.2 s \(call 1, "
                                 r"symbols of shape \(2, 2\)\); it is left running"):
            with jaxabs.host_program_errors():
                jax.block_until_ready(jax.jit(prog)(jnp.zeros((2, 2))))
    finally:
        release.set()
    fast = jaxabs.host_program(
        lambda s: np.zeros((s.shape[0], 1), np.float32), (1,), jnp.float32, timeout=5.0
    )
    np.testing.assert_array_equal(fast(jnp.zeros((3, 2))), np.zeros((3, 1)))
    with pytest.raises(ValueError, match=r"^host_program: `timeout` must be .*> 0"):
        jaxabs.host_program(hang, (1,), jnp.float32, timeout=0)


def test_call_counter_counts_host_calls():
    prog = jaxabs.host_program(lambda s: s[:, :1].astype(np.float32), (1,), jnp.float32)
    f = jax.jit(lambda x: jax.lax.scan(lambda c, _: (c + 1, prog(c)), x, None, length=7)[1])
    f(jnp.ones((4, 2)))
    assert prog.calls == 7


def test_errors_reach_the_caller_as_host_program_error_eager_and_under_jit():
    def broken(s):
        raise KeyError("no such symbol")

    prog = jaxabs.host_program(broken, (1,), jnp.float32)
    with pytest.raises(jaxabs.HostProgramError, match=r"'broken' raised KeyError.*call 1"):
        prog(jnp.zeros((2, 2)))  # a direct call re-raises the program's own error type
    with pytest.raises(jaxabs.HostProgramError, match=r"'broken' raised KeyError.*call 2"):
        with jaxabs.host_program_errors():
            jax.block_until_ready(jax.jit(prog)(jnp.zeros((2, 2))))

    @jaxabs.host_program_errors()
    def rollout(x):
        return jax.jit(jax.vmap(prog))(x).block_until_ready()

    with pytest.raises(jaxabs.HostProgramError, match="call 3"):
        rollout(jnp.zeros((3, 2, 2)))
    with pytest.raises(ZeroDivisionError):  # other errors pass through unchanged
        with jaxabs.host_program_errors():
            raise ZeroDivisionError("not a host program's")


def test_int64_actions_that_overflow_int32_are_refused_not_wrapped():
    prog = jaxabs.host_program(lambda s: np.full(s.shape[0], 2**31, np.int64), (), np.int64)
    assert prog.action_dtype == jnp.int32  # what JAX computes with (x64 off)
    with pytest.raises(jaxabs.HostProgramError, match=r"int64 actions in \[2147483648, "
                       r"2147483648\], outside int32's range.*would wrap"):
        prog(jnp.zeros((2, 1)))
    ok = jaxabs.host_program(lambda s: np.arange(s.shape[0], dtype=np.int64), (), np.int64)
    np.testing.assert_array_equal(ok(jnp.zeros((3, 1))), [0, 1, 2])
    lenient = jaxabs.host_program(lambda s: np.full(s.shape[0], -(2**40)), (), jnp.int32,
                                  strict_dtype=False)
    with pytest.raises(jaxabs.HostProgramError, match="would wrap"):
        lenient(jnp.zeros((1, 1)))


def test_strict_constructor_arguments():
    f = lambda s: s  # noqa: E731
    for shape, exc, msg in [("3", TypeError, r"`action_shape` must be a shape tuple.*'3'"),
                            ((1.7,), TypeError, r"`action_shape\[0\]` must be an int \(a float"),
                            ((-1,), ValueError, r"`action_shape\[0\]` must be an int >= 0"),
                            ((True,), TypeError, r"`action_shape\[0\]` must be an int, not a")]:
        with pytest.raises(exc, match=r"host_program: " + msg):
            jaxabs.host_program(f, shape, jnp.float32)
    with pytest.raises(TypeError, match="`action_dtype` must be a real or bool dtype"):
        jaxabs.host_program(f, (), jnp.complex64)
    with pytest.raises(TypeError, match="`action_dtype` must be a numpy/jax dtype"):
        jaxabs.host_program(f, (), "float33")
    with pytest.raises(TypeError, match="`timeout` must be a real number, got str"):
        jaxabs.host_program(f, (), jnp.float32, timeout="1")
    with pytest.raises(TypeError, match="`strict_dtype` must be a bool"):
        jaxabs.host_program(f, (), jnp.float32, strict_dtype=1)
    prog = jaxabs.host_program(f, (2,), jnp.float32)
    with pytest.raises(TypeError, match=r"`symbols` must be a real array \(complex"):
        prog(jnp.ones((2, 2), jnp.complex64))
    with pytest.raises(ValueError, match="zero-width"):
        prog(jnp.ones((0, 2)))


def test_bad_return_values_are_host_program_errors():
    ragged = jaxabs.host_program(lambda s: [[1.0], [1.0, 2.0]], (1,), jnp.float32, name="rag")
    with pytest.raises(jaxabs.HostProgramError, match="'rag' returned list"):
        ragged(jnp.zeros((2, 1)))
    cplx = jaxabs.host_program(lambda s: s.astype(np.complex64), (1,), jnp.float32, name="c")
    with pytest.raises(jaxabs.HostProgramError, match="'c' returned dtype complex64"):
        cplx(jnp.zeros((2, 1)))


def test_calls_from_threads_are_serialised():
    import threading
    import time

    active, overlaps = [0], [0]

    def slow(s):
        active[0] += 1
        overlaps[0] = max(overlaps[0], active[0])
        time.sleep(0.01)
        active[0] -= 1
        return s[:, :1].astype(np.float32)

    prog = jaxabs.host_program(slow, (1,), jnp.float32)
    threads = [threading.Thread(target=lambda: prog(jnp.ones((2, 1)))) for _ in range(6)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert prog.calls == 6 and overlaps[0] == 1


def test_host_program_fingerprint_is_its_content():
    from jaxabs._validate import fingerprint

    a = jaxabs.host_program(lambda s: s * 1.0, (1,), jnp.float32)
    b = jaxabs.host_program(lambda s: s * 2.0, (1,), jnp.float32)
    before = fingerprint(a)
    a(jnp.ones((2, 1)))  # the call counter is not part of it
    assert fingerprint(a) == before != fingerprint(b)


def test_a_call_after_a_timeout_runs_on_a_fresh_worker():
    # The first call hangs (until released) and times out; the hung worker cannot be killed,
    # so the next call must get a new one. On the old single worker it would queue behind the
    # hung call and time out too.
    import threading

    release = threading.Event()
    seen = []

    def slow_once(s):
        seen.append((threading.current_thread().name, threading.get_ident()))
        if len(seen) == 1:
            release.wait(10.0)
        return np.full((s.shape[0], 1), len(seen), np.float32)

    prog = jaxabs.host_program(slow_once, (1,), jnp.float32, timeout=0.3)
    try:
        with pytest.raises(jaxabs.HostProgramError, match=r"did not return within 0.3 s \(call 1"):
            prog(jnp.zeros((2, 2)))
        np.testing.assert_array_equal(prog(jnp.zeros((3, 2))), np.full((3, 1), 2.0))
        np.testing.assert_array_equal(prog(jnp.zeros((1, 2))), np.full((1, 1), 3.0))
    finally:
        release.set()
    assert prog.calls == 3
    # Thread ids: the hung thread is still alive at the second call, so a new worker has
    # another id; the third call reuses the second worker.
    assert seen[1][1] != seen[0][1] and seen[2][1] == seen[1][1]
    assert all(n.startswith("host_program-slow_once") for n, _ in seen)


@pytest.mark.parametrize("shape", [(-1,), (2, -3)])
def test_negative_action_shape_is_refused(shape):
    i = shape.index(min(shape))
    with pytest.raises(ValueError, match=rf"^host_program: `action_shape\[{i}\]` must be an int "
                                         rf">= 0, got int {min(shape)}\."):
        jaxabs.host_program(lambda s: s, shape, jnp.float32)
