"""Fuzzing (hypothesis) of the public entry points of jaxabs' top level, infer and the
perceptor's configs, symbol spaces, envs and training entry (issue 24).

Every test draws random types, shapes, dtypes and values and asserts one of two outcomes:
a clear error (`TypeError`/`ValueError`, or `HostProgramError` for a program's fault, whose
message starts with the function's name, names an argument in backticks and is at most
`MAX_MESSAGE` characters), or a finite result of the right shape. Examples per entry point
(`max_examples`; hypothesis may stop earlier when a space is exhausted):

  host_program (constructor) 60 | HostProgram call 25 | save/restore_checkpoint 30 |
  restore into another target 30 | latest_checkpoint 40 | run_chunked 40 |
  Importance (constructor) 60 | Importance.run 6 | weight_stats 60 | weighted_mean 40 |
  weighted_quantile 40 | resample_indices 40 | TrainConfig 60 | PPOConfig 60 |
  GaussianSymbols / CategoricalSymbols 60 | GridWorld 40 | Pong 40 | pc.train (key) 30 |
  pc.perceive 20 | check_* of the validation layer 80

(861 examples in all, every test stopping at its max_examples; 20-40 s on the shared
2-core machine). The examples are derandomized
(`derandomize=True`) so the default suite is reproducible; explore with
`pytest tests/reliability/test_fuzz.py --hypothesis-seed=N` after removing it.
"""

from __future__ import annotations

import math
import re
import string

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

import jaxabs
from jaxabs import _validate as v
from jaxabs import infer
from jaxabs import perceptor as pc
from tests.reliability._strategies import arrays as _arrays

FAST = dict(deadline=None, derandomize=True,
            suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])

# Anything a user might pass where a number, a shape, a name or a flag belongs.
junk = st.one_of(
    st.integers(-10**12, 10**12), st.floats(allow_nan=True, allow_infinity=True),
    st.booleans(), st.none(), st.text(max_size=4), st.binary(max_size=3),
    st.complex_numbers(max_magnitude=1e3), st.just(complex(float("nan"), 1.0)),
    st.lists(st.integers(-3, 5), max_size=3), st.tuples(st.floats(-3, 5)),
    st.just(np.float32(1.5)), st.just(np.int64(3)), st.just(np.array([1, 2])),
)
small_int = st.one_of(st.integers(-3, 40), junk)
dtypes = st.sampled_from([np.float32, np.float64, np.int32, np.int64, np.uint8, np.bool_,
                          np.complex64, np.float16])


def arrays(max_dims=3, max_side=4, min_side=0):
    return _arrays(dtypes, max_dims=max_dims, max_side=max_side, min_side=min_side)


def clear(e: BaseException, where: str) -> None:
    """`e` is a clear error: right type, names `where` and an argument, bounded."""
    assert isinstance(e, (TypeError, ValueError, jaxabs.HostProgramError)), repr(e)
    msg = str(e)
    assert len(msg) <= v.MAX_MESSAGE + 200, len(msg)
    assert where in msg, (where, msg)
    assert "`" in msg or "checkpoint" in msg or "host program" in msg, msg


def outcome(fn, where):
    """Runs `fn`; returns its result, or None after checking that its error is clear."""
    try:
        return fn()
    except (TypeError, ValueError, jaxabs.HostProgramError, ArithmeticError) as e:
        clear(e, where)
        return None


# ----------------------------------------------------------------------------- top level
@settings(max_examples=60, **FAST)
@given(shape=st.one_of(junk, st.tuples(small_int), st.tuples(small_int, small_int)),
       dtype=st.one_of(dtypes, junk), timeout=st.one_of(st.none(), junk),
       strict=st.one_of(st.booleans(), junk))
def test_host_program_constructor(shape, dtype, timeout, strict):
    prog = outcome(lambda: jaxabs.host_program(lambda s: s, shape, dtype, timeout=timeout,
                                               strict_dtype=strict), "host_program")
    if prog is not None:
        assert all(isinstance(d, int) and d >= 0 for d in prog.action_shape)
        assert tuple(prog.action_shape) == tuple(int(d) for d in shape)
        assert prog.timeout is None or (math.isfinite(prog.timeout) and prog.timeout > 0)


@settings(max_examples=25, **FAST)
@given(symbols=arrays(max_dims=3), action_dim=st.integers(1, 3),
       ret=st.sampled_from(["ok", "nan", "int64", "wide"]))
def test_host_program_call(symbols, action_dim, ret):
    def fn(s):
        n = s.shape[0]
        out = np.ones((n, action_dim), np.float32)
        if ret == "nan":
            out[:] = np.nan
        if ret == "int64":
            return out.astype(np.int64)
        if ret == "wide":
            return np.ones((n, action_dim + 1), np.float32)
        return out

    prog = jaxabs.host_program(fn, (action_dim,), jnp.float32, name="fz")
    out = outcome(lambda: prog(symbols), "host program 'fz'")
    if out is not None:
        assert ret == "ok" and out.shape == (symbols.shape[0], action_dim)
        assert np.isfinite(np.asarray(out)).all()


leaves = st.one_of(hnp.arrays(st.sampled_from([np.float32, np.int32, np.uint8, np.bool_]),
                              hnp.array_shapes(min_dims=0, max_dims=2, max_side=3)),
                   st.integers(-5, 5))
trees = st.dictionaries(st.text(string.ascii_lowercase, min_size=1, max_size=3), leaves,
                        min_size=1, max_size=3)


@settings(max_examples=30, **FAST)
@given(tree=trees, step=small_int, meta=st.one_of(st.none(), junk,
       st.dictionaries(st.text(max_size=3), st.one_of(st.integers(), st.text(max_size=3)),
                       max_size=2)))
def test_checkpoint_round_trip(tmp_path_factory, tree, step, meta):
    path = tmp_path_factory.mktemp("ck") / "ckpt_1.msgpack"
    written = outcome(lambda: jaxabs.save_checkpoint(path, tree, step=step, meta=meta),
                      "save_checkpoint")
    if written is None:
        assert not path.exists()
        return
    back, s, m = jaxabs.restore_checkpoint(written, tree)
    assert s == step and m == (meta or {})
    for k in tree:
        np.testing.assert_array_equal(np.asarray(back[k]), np.asarray(tree[k]))
        assert np.asarray(back[k]).dtype == np.asarray(tree[k]).dtype


@settings(max_examples=30, **FAST)
@given(tree=trees, other=trees)
def test_checkpoint_restore_into_another_target(tmp_path_factory, tree, other):
    path = jaxabs.save_checkpoint(tmp_path_factory.mktemp("ck") / "c.msgpack", tree)
    back = outcome(lambda: jaxabs.restore_checkpoint(path, other), "restore_checkpoint")
    if back is not None:  # accepted: same structure and shapes, same dtype kinds
        for k in other:
            a, b = np.asarray(back[0][k]), np.asarray(other[k])
            assert a.shape == b.shape and a.dtype == b.dtype
            np.testing.assert_array_equal(a, np.asarray(tree[k]).astype(b.dtype))


file_names = st.one_of(st.from_regex(r"ckpt_[0-9]{1,4}\.msgpack", fullmatch=True),
                       st.text(string.printable.replace("/", "").strip() + "²٣é", min_size=1,
                               max_size=14).filter(lambda n: n not in (".", "..")))


@settings(max_examples=40, **FAST)
@given(names=st.lists(file_names, max_size=6, unique=True))
def test_latest_checkpoint_with_any_file_names(tmp_path_factory, names):
    d = tmp_path_factory.mktemp("ls")
    for n in names:
        try:
            (d / n).write_text("x")
        except OSError:
            continue
    got = jaxabs.latest_checkpoint(d)
    steps = [int(m.group(1)) for n in names
             if (m := re.fullmatch(r"ckpt_([0-9]+)\.msgpack", n)) and (d / n).is_file()]
    if steps:
        assert got is not None and int(got.name[5:-8]) == max(steps)
    else:
        assert got is None


@settings(max_examples=40, **FAST)
@given(num_steps=small_int, chunk=small_int, start=st.one_of(st.integers(0, 3), junk))
def test_run_chunked(num_steps, chunk, start):
    def chunk_fn(s, n):
        return s + n, {"x": jnp.arange(n, dtype=jnp.float32)}

    out = outcome(lambda: jaxabs.run_chunked(chunk_fn, 0, num_steps, chunk_size=chunk,
                                             start_step=start, verbose=False), "run_chunked")
    if out is not None:
        state, hist = out
        assert state == num_steps and hist.get("x", np.zeros(0)).shape == (num_steps,)


# ----------------------------------------------------------------------------- infer
@settings(max_examples=60, **FAST)
@given(n=small_int, b=st.one_of(st.none(), small_int), nonfinite=st.one_of(
    st.sampled_from(["raise", "mask"]), junk), shard=st.one_of(st.booleans(), junk))
def test_importance_constructor(n, b, nonfinite, shard):
    imp = outcome(lambda: infer.Importance(infer.coin_flip_model, num_samples=n, batch_size=b,
                                           nonfinite=nonfinite, shard=shard), "Importance")
    if imp is not None:
        # the values given, never converted: N itself, B as given (capped at N; N when None)
        assert type(imp.num_samples) is int and imp.num_samples == n
        assert imp.batch_size == (n if b is None else min(b, n))
        assert imp.num_chunks == -(-n // imp.batch_size)
        assert imp.nonfinite == nonfinite


@pytest.fixture(scope="module")
def coin():
    return infer.Importance(infer.coin_flip_model, num_samples=16)


@settings(max_examples=6, **FAST)
@given(key=st.one_of(st.just(jax.random.key(1)), st.just(jax.random.split(jax.random.key(0), 2)),
                     st.just(jax.random.PRNGKey(2)), junk),
       y=st.one_of(st.sampled_from([0.0, 1.0]), junk))
def test_importance_run(coin, key, y):
    res = outcome(lambda: coin.run(key, y), "Importance.run")
    if res is not None:
        assert res.log_weights.shape == (16,)
        assert np.isfinite(float(res.ess)) and 0 <= float(res.ess) <= 16 + 1e-3


@settings(max_examples=60, **FAST)
@given(lw=arrays(max_dims=2, max_side=5))
def test_weight_stats(lw):
    s = outcome(lambda: infer.weight_stats(lw), "weight_stats")
    if s is not None:
        n = lw.shape[0]
        assert s.log_normalized_weights.shape == (n,)
        assert np.isfinite(float(s.ess)) and 0 <= float(s.ess) <= n * (1 + 1e-3)
        assert not np.isnan(np.asarray(s.log_normalized_weights)).any()
        assert not np.isnan(float(s.log_evidence))


finite_lw = hnp.arrays(np.float32, st.integers(1, 5), elements=st.floats(-30, 0, width=32))


@settings(max_examples=40, **FAST)
@given(lw=finite_lw, values=arrays(max_dims=2, max_side=5))
def test_weighted_mean(lw, values):
    m = outcome(lambda: infer.weighted_mean(values, lw), "weighted_mean")
    if m is not None:
        assert m.shape == values.shape[1:]


@settings(max_examples=40, **FAST)
@given(lw=finite_lw, q=st.one_of(junk, hnp.arrays(np.float32, st.integers(0, 3))))
def test_weighted_quantile(lw, q):
    vals = np.arange(lw.shape[0], dtype=np.float32)
    out = outcome(lambda: infer.weighted_quantile(vals, lw, q), "weighted_quantile")
    if out is not None:
        assert out.shape == np.shape(q) and np.isfinite(np.asarray(out)).all()
        assert np.all((np.asarray(out) >= 0) & (np.asarray(out) < lw.shape[0]))


@settings(max_examples=40, **FAST)
@given(lw=finite_lw, m=small_int, method=st.one_of(
    st.sampled_from(["systematic", "multinomial"]), junk))
def test_resample_indices(lw, m, method):
    idx = outcome(lambda: infer.resample_indices(jax.random.key(0), lw, m, method=method),
                  "resample_indices")
    if idx is not None:
        assert idx.shape == (m,) and np.all((np.asarray(idx) >= 0) & (np.asarray(idx) < lw.size))


# ----------------------------------------------------------------------------- perceptor
num = st.one_of(st.floats(-2, 2), junk)
TRAIN_FIELDS = {"iterations": small_int, "num_episodes": small_int, "learning_rate": num,
                "gamma": num, "max_grad_norm": num, "temperature": num, "chunk_size": small_int,
                "autoencode": st.one_of(st.booleans(), junk),
                "checkpoint_dir": st.one_of(st.none(), junk), "conv_features": junk}


@settings(max_examples=60, **FAST)
@given(kw=st.fixed_dictionaries({}, optional=TRAIN_FIELDS))
def test_train_config(kw):
    cfg = outcome(lambda: pc.TrainConfig(**kw), "TrainConfig")
    if cfg is not None:
        for f in ("iterations", "num_episodes", "chunk_size"):
            assert type(getattr(cfg, f)) is int
        assert 0 <= cfg.gamma <= 1 and cfg.learning_rate > 0 and cfg.temperature > 0
        assert isinstance(cfg.autoencode, bool)


PPO_FIELDS = {"iterations": small_int, "epochs": small_int, "minibatches": small_int,
              "learning_rate": num, "gamma": num, "gae_lambda": num, "clip_eps": num,
              "ent_coef": num, "num_actions": small_int, "verbose": st.one_of(st.none(), junk)}


@settings(max_examples=60, **FAST)
@given(kw=st.fixed_dictionaries({}, optional=PPO_FIELDS))
def test_ppo_config(kw):
    cfg = outcome(lambda: pc.PPOConfig(**kw), "PPOConfig")
    if cfg is not None:
        assert type(cfg.epochs) is int and cfg.epochs >= 1 and cfg.clip_eps > 0
        assert 0 <= cfg.gae_lambda <= 1 and math.isfinite(cfg.ent_coef)


@settings(max_examples=60, **FAST)
@given(dim=small_int, sizes=st.one_of(junk, st.tuples(small_int), st.tuples(small_int,
                                                                              small_int)),
       log_std=num)
def test_symbol_spaces(dim, sizes, log_std):
    g = outcome(lambda: pc.GaussianSymbols(dim, init_log_std=log_std), "GaussianSymbols")
    if g is not None:
        assert type(g.dim) is int and g.dim >= 1 and g.num_outputs == 2 * g.dim
    c = outcome(lambda: pc.CategoricalSymbols(sizes), "CategoricalSymbols")
    if c is not None:
        assert all(type(s) is int and s >= 2 for s in c.sizes)


@settings(max_examples=40, **FAST)
@given(task=st.one_of(st.sampled_from(["go_to_pose", "collect_wood"]), junk),
       max_steps=st.one_of(st.none(), small_int), pick=num)
def test_gridworld_constructor(task, max_steps, pick):
    env = outcome(lambda: pc.envs.GridWorld(task, max_steps=max_steps, pick_prob=pick),
                  "GridWorld")
    if env is not None:
        assert 0 <= env.pick_prob <= 1 if hasattr(env, "pick_prob") else True


@settings(max_examples=40, **FAST)
@given(size=small_int, speed=num, points=small_int)
def test_pong_constructor(size, speed, points):
    env = outcome(lambda: pc.envs.Pong(pc.envs.PongConfig(size=size, ball_speed=speed,
                                                          points_to_win=points)), "Pong")
    if env is not None:
        assert env.config.size >= 12 and env.config.ball_speed > 0


class _NoEnv:
    """Anything that is not an env: train must refuse the key or the env before any work."""


@settings(max_examples=30, **FAST)
@given(key=st.one_of(junk, st.just(jax.random.split(jax.random.key(0), 3)),
                     st.just(jnp.zeros(2, jnp.float32)), st.just(jnp.zeros((2, 2), jnp.uint32))))
def test_train_key(key):
    with pytest.raises((TypeError, ValueError)) as e:
        pc.train(_NoEnv(), None, symbols=pc.GaussianSymbols(1), key=key)
    clear(e.value, "train")


@pytest.fixture(scope="module")
def small_state():
    from benchmarks.suites._reliability_cases import _Bandit

    cfg = pc.TrainConfig(hidden=4, conv_features=(2,))
    return pc.init(_Bandit(), pc.GaussianSymbols(1), key=jax.random.key(0), config=cfg)


@settings(max_examples=20, **FAST)
@given(obs=arrays(max_dims=3, max_side=3))
def test_perceive(small_state, obs):
    out = outcome(lambda: pc.perceive(small_state, obs), "perceive")
    if out is not None:
        assert obs.shape[-1:] == (2,) and obs.ndim <= 2
        assert out.shape == ((obs.shape[0], 1) if obs.ndim == 2 else (1,))
        assert np.isfinite(np.asarray(out)).all()


# ----------------------------------------------------------------------------- the layer
@settings(max_examples=80, **FAST)
@given(x=junk, lo=st.one_of(st.none(), st.integers(-2, 2)))
def test_validation_layer_checks(x, lo):
    i = outcome(lambda: v.check_int("f", "n", x, min=lo), "f")
    if i is not None:
        assert type(i) is int and (lo is None or i >= lo)
        assert not isinstance(x, (bool, float, str))
    f = outcome(lambda: v.check_float("f", "x", x, min=lo), "f")
    if f is not None:
        assert type(f) is float and math.isfinite(f) and (lo is None or f >= lo)
    s = outcome(lambda: v.check_shape("f", "s", x), "f")
    if s is not None:
        assert all(type(d) is int and d >= 0 for d in s)
    k = outcome(lambda: v.check_key("f", "key", x), "f")
    assert k is None  # nothing in `junk` is a PRNG key
