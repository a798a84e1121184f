"""Cart-pole envs: gym's equations, conventions, frame stacking, MJX == twin."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxabs import perceptor as pc
from jaxabs.testing import check_jit_vmap
from tests.perceptor._gym_reference import THETA_THRESHOLD, gym_step


@pytest.fixture(scope="module")
def twin():
    return pc.envs.CartPoleTwin()


@pytest.fixture(scope="module")
def mjx_env():
    return pc.envs.CartPole()


def _set_state(env, state, s):
    info = dict(state.info)
    info["symbols"] = jnp.asarray(s, jnp.float32)
    return state.replace(info=info)


def test_twin_one_step_matches_gym(twin, key):
    states = np.asarray(jax.random.uniform(key, (64, 4), minval=-0.5, maxval=0.5))
    actions = np.arange(64) % 2
    base = twin.reset(key)
    step = jax.jit(twin.step)
    for s, a in zip(states, actions, strict=True):
        got = np.asarray(step(_set_state(twin, base, s), jnp.int32(a)).info["symbols"])
        want, _ = gym_step(s, a)
        np.testing.assert_allclose(got, want, rtol=1e-5, atol=1e-6)


def test_twin_trajectory_matches_gym(twin, key):
    k1, k2 = jax.random.split(key)
    state = twin.reset(k1)
    actions = np.asarray(jax.random.bernoulli(k2, 0.5, (40,))).astype(int)
    ref = np.asarray(state.info["symbols"], np.float64)
    step = jax.jit(twin.step)
    for a in actions:
        ref, term = gym_step(ref, a)
        state = step(state, jnp.int32(a))
        if term:
            assert float(state.done) == 1.0
            break
        np.testing.assert_allclose(np.asarray(state.info["symbols"]), ref, atol=2e-5)
        assert float(state.reward) == 1.0 and float(state.done) == 0.0


def test_action_one_pushes_right(twin, key):
    s0 = _set_state(twin, twin.reset(key), np.zeros(4))
    right = twin.step(s0, jnp.int32(1)).info["symbols"]
    right = twin.step(twin.step(s0, jnp.int32(1)), jnp.int32(1)).info["symbols"]
    left = twin.step(twin.step(s0, jnp.int32(0)), jnp.int32(0)).info["symbols"]
    assert right[0] > 0 and right[1] > 0 and left[0] < 0 and left[1] < 0
    assert right[3] < 0 and left[3] > 0  # pushing the cart right tips the pole left


def test_reset_is_uniform_in_005(twin, key):
    s = np.asarray(jax.vmap(twin.reset)(jax.random.split(key, 2000)).info["symbols"])
    assert s.shape == (2000, 4)
    assert np.all(np.abs(s) <= 0.05)
    assert np.all(s.max(0) > 0.049) and np.all(s.min(0) < -0.049)
    np.testing.assert_allclose(s.mean(0), 0.0, atol=3 * 0.05 / np.sqrt(3 * 2000))


@pytest.mark.parametrize("s, done", [([2.39, 0.0, 0.0, 0.0], False), ([2.41, 1.0, 0.0, 0.0], True),
                                     ([-2.41, -1.0, 0.0, 0.0], True),
                                     ([0.0, 0.0, THETA_THRESHOLD - 1e-3, 0.0], False),
                                     ([0.0, 0.0, THETA_THRESHOLD + 2e-3, 1.0], True),
                                     ([0.0, 0.0, -THETA_THRESHOLD - 2e-3, -1.0], True)])
def test_termination(twin, key, s, done):
    # Place the state one step *before* `s` so that the step lands on it (zero accelerations
    # matter little: we only check the done flag against gym's test on the new state).
    state = _set_state(twin, twin.reset(key), s)
    nxt = twin.step(state, jnp.int32(1))
    _, want = gym_step(s, 1)
    assert bool(nxt.done) == want
    assert float(nxt.reward) == 1.0  # the terminating step still pays 1, as in gym
    if want:
        again = twin.step(nxt, jnp.int32(0))  # absorbing
        assert float(again.done) == 1.0 and float(again.reward) == 0.0
        np.testing.assert_array_equal(again.info["symbols"], nxt.info["symbols"])
        np.testing.assert_array_equal(again.obs, nxt.obs)
    del done


def test_truncation_after_200_steps(twin, key):
    env = twin
    state = _set_state(env, env.reset(key), np.zeros(4))
    prog = pc.programs.lqr_jax()

    def body(s, _):
        a = prog(s.info["symbols"][None])[0]
        n = env.step(s, a)
        return n, (n.reward, n.done, n.info["truncation"])

    _, (r, d, tr) = jax.lax.scan(body, state, None, length=205)
    assert float(r.sum()) == 200.0
    assert np.all(np.asarray(d[:199]) == 0) and np.all(np.asarray(d[199:]) == 1)
    assert float(tr[199]) == 1.0


def test_frame_stacking(twin, key):
    s0 = twin.reset(key)
    assert s0.obs.shape == (32, 128, 4) and s0.obs.dtype == jnp.float32
    frame0 = pc.envs.render_frame(s0.info["symbols"])
    for i in range(4):
        np.testing.assert_allclose(s0.obs[..., i], frame0)
    s1 = twin.step(s0, jnp.int32(1))
    np.testing.assert_allclose(s1.obs[..., :3], s0.obs[..., 1:])
    np.testing.assert_allclose(s1.obs[..., 3], pc.envs.render_frame(s1.info["symbols"]))
    assert float(s1.obs.min()) >= 0.0 and float(s1.obs.max()) <= 1.0


def test_twin_step_jit_vmap(twin, key):
    k = jax.random.split(key, 3)
    states = [twin.reset(k[i]) for i in range(3)]
    check_jit_vmap(lambda s, a: twin.step(s, a), [(states[i], jnp.int32(i % 2)) for i in range(3)],
                   atol=2e-5)  # frames: one-pixel coverage ramps amplify float32 fusion error
    check_jit_vmap(twin.reset, [(k[0],), (k[1],)], atol=2e-5)


def test_mjx_matches_twin_and_gym(twin, mjx_env, key):
    k1, k2 = jax.random.split(key)
    actions = jax.random.bernoulli(k2, 0.5, (50,)).astype(jnp.int32)

    def run(env):
        def body(s, a):
            n = env.step(s, a)
            return n, (n.info["symbols"], n.done, n.obs[..., -1])

        return jax.jit(lambda: jax.lax.scan(body, env.reset(k1), actions)[1])()

    sm, dm, om = run(mjx_env)
    st, dt, ot = run(twin)
    np.testing.assert_array_equal(np.asarray(dm), np.asarray(dt))
    alive = int(np.argmax(np.asarray(dt) > 0)) if np.any(np.asarray(dt) > 0) else 50
    np.testing.assert_allclose(np.asarray(sm[:alive]), np.asarray(st[:alive]), atol=1e-4)
    np.testing.assert_allclose(np.asarray(om[:alive]), np.asarray(ot[:alive]), atol=2e-3)
    # And against the float64 gym transcription.
    # (jitted: an eager MJX reset dispatches op by op, ~25 s on a 2-core CPU)
    ref = np.asarray(jax.jit(mjx_env.reset)(k1).info["symbols"], np.float64)
    for t in range(min(alive, 30)):
        ref, _ = gym_step(ref, int(actions[t]))
        np.testing.assert_allclose(np.asarray(sm[t]), ref, atol=1e-4)
    assert mjx_env.backend == "mjx"
    assert mjx_env.observation_size == (32, 128, 4) and mjx_env.action_size == 1


def test_mjx_inertials_are_gyms(mjx_env):
    m = mjx_env.sys.mj_model
    np.testing.assert_allclose(m.body_mass[1:], [1.0, 0.1])
    np.testing.assert_allclose(m.body_ipos[2], [0.0, 0.0, 0.5])
    np.testing.assert_allclose(m.body_inertia[2][:2], 0.1 * 1.0**2 / 12, rtol=1e-6)
    np.testing.assert_allclose(m.dof_damping, 0.0)
    assert m.opt.timestep == pytest.approx(0.02)


def test_mjx_bad_backend():
    with pytest.raises(ValueError, match="backend"):
        pc.envs.CartPole(backend="generalized")
