"""jaxabs.loop on toy tasks: each piece, errors, and one joint round that improves."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxabs import loop
from jaxabs import perceptor as pc
from jaxabs import pimachine as pm

W = np.array([2.0, -1.0], np.float32)  # the expert's law: a = 2 s0 - s1


def _env(horizon=4):
    """Observations = the 2-d state (a new one each step); reward -(a - W.s)^2."""
    def init(k):
        return {"symbols": jax.random.uniform(k, (2,), minval=-1.0, maxval=1.0)}

    def step(k, z, a, t):
        err = jnp.reshape(a, ()) - z["symbols"] @ W
        return init(k), -(err ** 2), jnp.bool_(False)

    return pc.envs.FunctionalEnv(init, step, lambda z: z["symbols"], horizon=horizon, name="lin")


def _expert(s):
    return s @ jnp.asarray(W)


SPEC = pm.Spec(actions={"u": 1}, functions=loop.LINEAR)


def test_collect_shapes_and_values(key):
    demos = loop.collect(_env(), _expert, key=key, num=3, length=4)
    assert demos["observations"].shape == (3, 4, 2) and demos["actions"].shape == (3, 4)
    np.testing.assert_allclose(demos["actions"], demos["symbols"] @ W, rtol=1e-6)
    np.testing.assert_array_equal(demos["mask"], np.ones((3, 4)))


def test_induce_on_true_symbols_recovers_the_law_and_to_jax_runs_it(key):
    demos = loop.collect(_env(), _expert, key=key, num=8, length=4)
    res = loop.induce(demos, SPEC, key=key, variables=["a", "b"], max_iterations=10)
    fn = pm.to_jax(res.program, ["a", "b"])
    s = jnp.array([[1.0, 0.0], [0.0, 1.0], [0.5, 0.5]])
    np.testing.assert_allclose(np.asarray(fn(s)), [2.0, -1.0, 0.5], atol=1e-4)
    tr = loop.to_trace(demos, SPEC, variables=["a", "b"])
    _, th = pm.execute(res.program, tr)
    np.testing.assert_allclose(np.asarray(fn(demos["symbols"].reshape(-1, 2))), th[:, 0],
                               rtol=1e-5, atol=1e-6)
    assert loop.relative_error(fn, demos["symbols"], demos["actions"]) < 1e-3


def test_to_trace_masks_and_subsamples(key):
    demos = loop.collect(_env(), _expert, key=key, num=2, length=4)
    demos["mask"] = np.array([[1, 1, 1, 1], [1, 1, 0, 0]], np.float32)
    tr = loop.to_trace(demos, SPEC)
    assert tr.length == 6 and list(tr.variables) == ["z0", "z1"]
    assert loop.to_trace(demos, SPEC, max_steps=3).length == 3


@pytest.mark.slow  # ~17 s on the shared 2-core machine (compiles dominate)
def test_one_round_improves_the_toy_task(key):
    env = _env()
    demos = loop.collect(env, _expert, key=key, num=16, length=4)
    del demos["symbols"]  # from observations only
    tcfg = pc.TrainConfig(iterations=150, num_episodes=8, episode_length=4, hidden=16,
                          learning_rate=1e-2, verbose=False)
    cfg = loop.LoopConfig(rounds=1, induce_iterations=5, eval_episodes=64,
                          perceptor=loop.PerceptorConfig(train=tcfg, pretrain_steps=0,
                                                         reward_coef=0.0, agreement_batch=64))
    res = loop.run(env, demos, SPEC, symbols=pc.GaussianSymbols(2), key=key, config=cfg)
    (h,) = res.history
    # before: the law induced on an untrained perceptor's symbols; after: trained through it
    assert h["return_after"] > 0.5 * h["return_before"] and h["return_after"] > -0.3, h
    assert h["agreement"] < 0.2
    assert res.variables == ("z0", "z1") and str(res.program.rounded(4)) == h["program"]


@pytest.mark.slow  # ~13 s: the rollout + loss compile
def test_train_perceptor_reward_only(key):
    env = _env(horizon=2)
    demos = loop.collect(env, _expert, key=key, num=2, length=2)
    tcfg = pc.TrainConfig(iterations=2, num_episodes=4, episode_length=2, hidden=8,
                          verbose=False)
    cfg = loop.PerceptorConfig(train=tcfg, pretrain_steps=0, agreement_coef=0.0)
    state = loop.pretrain(env, demos, symbols=pc.GaussianSymbols(2), key=key, config=cfg)
    fn = pm.to_jax(pm.parse("(u (+ z0 z1))"), ["z0", "z1"])
    new, hist = loop.train_perceptor(env, fn, demos, state=state, key=key, config=cfg)
    assert hist["env_steps"].tolist() == [8.0, 16.0] and int(new.step) == 2
    assert np.all(hist["mean_return"] < 0)


def test_errors(key):
    env = _env()
    demos = loop.collect(env, _expert, key=key, num=2, length=4)
    with pytest.raises(TypeError, match=r"loop.induce: `demonstrations` must be a dict"):
        loop.induce([1], SPEC, key=key)
    with pytest.raises(ValueError, match=r"must be a dict with 'actions'"):
        loop.induce({"observations": demos["observations"]}, SPEC, key=key)
    with pytest.raises(ValueError, match=r"a dict with keys among .*unknown keys \['acts'\]"):
        loop.induce({**demos, "acts": 1}, SPEC, key=key)
    with pytest.raises(ValueError, match=r"demonstrations\['actions'\]` must be an array "
                                         r"\[D=2, T=4"):
        loop.induce({**demos, "actions": demos["actions"][:, :3]}, SPEC, key=key)
    with pytest.raises(ValueError, match=r"loop.to_trace: `demonstrations` must be a dict "
                                         r"with the true 'symbols'"):
        loop.to_trace({k: v for k, v in demos.items() if k != "symbols"}, SPEC)
    with pytest.raises(ValueError, match=r"`variables` must be 2 names"):
        loop.to_trace(demos, SPEC, variables=["a"])
    with pytest.raises(ValueError, match=r"`spec` must be a per-step spec with one action"):
        loop.to_trace(demos, pm.Spec(actions={"u": 1, "v": 1}))
    with pytest.raises(ValueError, match=r"actions of dimension 2"):
        loop.to_trace(demos, pm.Spec(actions={"u": 2}))
    with pytest.raises(TypeError, match=r"loop.run: `symbols` must be a pc.GaussianSymbols"):
        loop.run(env, demos, SPEC, symbols=pc.CategoricalSymbols((2,)), key=key)
    with pytest.raises(ValueError, match=r"loop.run: `symbols` must be a pc.GaussianSymbols\(2\)"):
        loop.run(env, demos, SPEC, symbols=pc.GaussianSymbols(3), key=key)
    with pytest.raises(ValueError, match=r"PerceptorConfig: `reward_coef` must be > 0 where"):
        loop.PerceptorConfig(reward_coef=0.0, agreement_coef=0.0)
    with pytest.raises(ValueError, match=r"LoopConfig: `rounds` must be"):
        loop.LoopConfig(rounds=0)
    with pytest.raises(TypeError, match=r"LoopConfig: `perceptor` must be a loop.PerceptorConfig"):
        loop.LoopConfig(perceptor=pc.TrainConfig())
    with pytest.raises(TypeError, match=r"loop.collect: `env` must be an env with the true"):
        loop.collect(_NoTruth(), _expert, key=key, num=1, length=1)


class _NoTruth:
    """An env whose state carries no true symbols."""

    def reset(self, k):
        return _env().reset(k).replace(info={})

    def step(self, s, a):
        return s


def test_linear_law_is_the_least_squares_affine_program():
    rng = np.random.default_rng(0)
    a, b = rng.normal(size=(2, 50))
    tr = pm.Trace({"a": a, "b": b}, ["u"] * 50, 3.0 * a - 0.5 * b + 2.0)
    prog = loop.linear_law(tr)
    assert str(prog.rounded(3)) == "(u (+ (+ (* 3.0 a) (* -0.5 b)) 2.0))"
    with pytest.raises(ValueError, match=r"loop.linear_law: `trace` must be a per-step trace"):
        loop.linear_law(pm.Trace({"p": np.ones((3, 2))}, ["u"] * 3, np.ones(3)))
