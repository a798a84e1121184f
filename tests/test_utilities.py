"""Tests of the shared utilities: progress, checkpoints, sharding, the jit/vmap checker."""

import os
import subprocess
import sys
import textwrap
from pathlib import Path
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import optax
import pytest

import jaxabs
from jaxabs.testing import TraceCounter, assert_trees_close, check_jit_vmap


class TrainState(NamedTuple):
    params: dict
    opt_state: optax.OptState
    step: jax.Array


def _state():
    params = {"w": jnp.arange(6.0).reshape(2, 3), "b": jnp.zeros(3)}
    opt = optax.adam(1e-2)
    return TrainState(params, opt.init(params), jnp.zeros([], jnp.int32)), opt


# Progress ------------------------------------------------------------------


def test_run_chunked_runs_all_steps_and_collects_history():
    counter = TraceCounter(
        lambda s, n: jax.lax.scan(
            lambda c, _: (c + 1, {"value": c.astype(jnp.float32)}), s, None, length=n
        )
    )
    chunk = jax.jit(counter, static_argnums=1)
    calls = []
    state, hist = jaxabs.run_chunked(
        chunk,
        jnp.zeros([], jnp.int32),
        10,
        chunk_size=4,
        verbose=False,
        callback=lambda step, s, m: calls.append(int(step)),
    )
    assert int(state) == 10
    np.testing.assert_array_equal(hist["value"], np.arange(10))
    assert calls == [4, 8, 10]
    assert counter.count == 2  # chunk of 4 and the last chunk of 2: two shapes only


def test_run_chunked_resume_counts_from_start_step():
    chunk = jax.jit(lambda s, n: (s + n, {"x": jnp.zeros(n)}), static_argnums=1)
    steps = []
    jaxabs.run_chunked(
        chunk,
        0,
        5,
        chunk_size=5,
        verbose=False,
        start_step=20,
        callback=lambda step, s, m: steps.append(step),
    )
    assert steps == [25]


def test_run_chunked_bad_arguments():
    with pytest.raises(ValueError, match="chunk_size"):
        jaxabs.run_chunked(lambda s, n: (s, {}), 0, 3, chunk_size=0)
    with pytest.raises(ValueError, match="num_steps"):
        jaxabs.run_chunked(lambda s, n: (s, {}), 0, -1, chunk_size=2)


def test_progress_prints_when_verbose(capsys):
    with jaxabs.Progress(total=4, desc="demo", verbose=True) as p:
        p.update(2, {"loss": 0.5})
        p.update(2, {"loss": 0.25})
    err = capsys.readouterr().err
    assert "demo" in err and "4/4" in err and "loss=0.25" in err


def test_progress_silent_when_not_verbose(capsys):
    with jaxabs.Progress(total=4, desc="demo", verbose=False) as p:
        p.update(4)
    assert capsys.readouterr().err == ""


# Checkpoints ---------------------------------------------------------------


def test_checkpoint_roundtrip_namedtuple_optimizer_state(tmp_path):
    state, opt = _state()
    grads = jax.tree_util.tree_map(jnp.ones_like, state.params)
    updates, opt_state = opt.update(grads, state.opt_state)
    state = TrainState(
        optax.apply_updates(state.params, updates), opt_state, jnp.array(7, jnp.int32)
    )
    path = jaxabs.save_checkpoint(tmp_path / "ckpt_7.msgpack", state, step=7, meta={"note": "x"})
    template, _ = _state()
    restored, step, meta = jaxabs.restore_checkpoint(path, template)
    assert step == 7 and meta == {"note": "x"}
    assert type(restored) is TrainState
    assert_trees_close(restored, state, rtol=0, atol=0)
    assert restored.step.dtype == np.int32
    # No temporary files are left behind.
    assert sorted(p.name for p in tmp_path.iterdir()) == ["ckpt_7.msgpack"]


def test_checkpoint_is_not_a_pickle(tmp_path):
    state, _ = _state()
    path = jaxabs.save_checkpoint(tmp_path / "c.msgpack", state)
    assert not path.read_bytes().startswith(b"\x80")  # pickle protocol marker


def test_checkpoint_refuses_mismatched_target_and_garbage(tmp_path):
    state, _ = _state()
    path = jaxabs.save_checkpoint(tmp_path / "c.msgpack", state)
    wrong = state._replace(params={"w": jnp.zeros((3, 3)), "b": jnp.zeros(3)})
    with pytest.raises(ValueError, match=r"^restore_checkpoint: .*c.msgpack: field "
                                         r"`tree.params\['w'\]` has shape \(2, 3\), the target "
                                         r"expects \(3, 3\)\.$"):
        jaxabs.restore_checkpoint(path, wrong)
    bad = tmp_path / "bad.msgpack"
    bad.write_bytes(b"not a checkpoint")
    with pytest.raises(ValueError, match=r"^restore_checkpoint: .*bad.msgpack is not a valid "
                                         r"checkpoint"):
        jaxabs.restore_checkpoint(bad, state)
    truncated = tmp_path / "trunc.msgpack"
    truncated.write_bytes(path.read_bytes()[:40])
    with pytest.raises(ValueError, match=r"^restore_checkpoint: .*trunc.msgpack is not a valid "
                                         r"checkpoint \(Unpack failed"):
        jaxabs.restore_checkpoint(truncated, state)
    with pytest.raises(FileNotFoundError, match=r"^restore_checkpoint: no checkpoint at "
                                                r".*missing.msgpack\.$"):
        jaxabs.restore_checkpoint(tmp_path / "missing.msgpack", state)


def test_latest_checkpoint(tmp_path):
    assert jaxabs.latest_checkpoint(tmp_path) is None
    for s in (5, 40, 12):
        jaxabs.save_checkpoint(tmp_path / f"ckpt_{s}.msgpack", {"x": jnp.zeros(1)}, step=s)
    assert jaxabs.latest_checkpoint(tmp_path).name == "ckpt_40.msgpack"


# Sharding ------------------------------------------------------------------


def test_shard_batch_single_device_is_a_noop_numerically():
    x = {"a": jnp.arange(8.0).reshape(4, 2), "b": jnp.arange(4)}
    y = jaxabs.shard_batch(x)
    assert_trees_close(y, x, rtol=0, atol=0)


def test_shard_batch_errors():
    with pytest.raises(ValueError, match="different batch sizes"):
        jaxabs.shard_batch({"a": jnp.zeros((4, 2)), "b": jnp.zeros(3)})
    with pytest.raises(ValueError, match="leading batch axis"):
        jaxabs.shard_batch({"a": jnp.float32(1.0)})


def test_pad_batch():
    x = {"a": jnp.arange(5.0)}
    padded, n = jaxabs.pad_batch(x, 4)
    assert n == 5
    np.testing.assert_array_equal(padded["a"], [0, 1, 2, 3, 4, 4, 4, 4])


def test_shard_batch_on_four_fake_devices_gives_unsharded_numbers():
    script = textwrap.dedent("""
        import json, os
        import jax, jax.numpy as jnp, numpy as np
        import jaxabs
        assert len(jax.devices()) == 4, jax.devices()
        x = jax.random.normal(jax.random.key(0), (8, 16))
        w = jax.random.normal(jax.random.key(1), (16, 5))
        f = jax.jit(lambda x: jnp.tanh(x @ w).sum(axis=1) + (x ** 2).mean(axis=1))
        ref = np.asarray(f(x))
        xs = jaxabs.shard_batch(x)
        assert len(xs.sharding.device_set) == 4
        out = f(xs)
        padded, n = jaxabs.pad_batch(x[:6], 4)
        out6 = f(jaxabs.shard_batch(padded))[:n]
        err6 = np.abs(np.asarray(out6) - np.asarray(f(x[:6]))).max()
        print(json.dumps({"max_err": float(np.abs(np.asarray(out) - ref).max()),
                          "max_err6": float(err6)}))
    """)
    env = dict(
        os.environ, XLA_FLAGS="--xla_force_host_platform_device_count=4", JAX_PLATFORMS="cpu"
    )
    res = subprocess.run(
        [sys.executable, "-c", script],
        capture_output=True,
        text=True,
        env=env,
        timeout=120,
        cwd=Path(__file__).parent,
    )
    assert res.returncode == 0, res.stderr
    import json

    errs = json.loads(res.stdout.strip().splitlines()[-1])
    assert errs["max_err"] < 1e-5 and errs["max_err6"] < 1e-5


# The shared checker itself --------------------------------------------------


def test_check_jit_vmap_accepts_pure_function(key):
    args = [(jax.random.normal(k, (3,)),) for k in jax.random.split(key, 3)]
    check_jit_vmap(lambda x: jnp.sin(x) * 2, args)


def test_check_jit_vmap_catches_retrace():
    # A Python float argument is a different static-ish value each call via closure-free
    # shapes: different shapes force a retrace, which the checker must flag.
    args = [(jnp.zeros(3),), (jnp.zeros(4),)]
    with pytest.raises(AssertionError, match="traced 2 times"):
        check_jit_vmap(lambda x: x + 1, args, check_vmap=False)


def test_check_jit_vmap_catches_vmap_mismatch():
    # A host program that (wrongly) normalises over the whole batch it is handed: under vmap
    # it sees all rows at once, so vmap differs from stacked calls. The checker must say so.
    prog = jaxabs.host_program(lambda s: (s - s.mean()).astype(np.float32), (2,), jnp.float32)
    f = lambda x: prog(x[None])[0]
    args = [(jnp.array([1.0, 2.0]),), (jnp.array([3.0, 5.0]),)]
    with pytest.raises(AssertionError, match="vmap vs stacked eager"):
        check_jit_vmap(f, args)


def test_checkpoint_detects_a_flipped_byte(tmp_path):
    state, _ = _state()
    path = jaxabs.save_checkpoint(tmp_path / "c.msgpack", state)
    data = bytearray(path.read_bytes())
    data[-10] ^= 0x01  # inside the float data
    path.write_bytes(bytes(data))
    with pytest.raises(ValueError, match="corrupted"):
        jaxabs.restore_checkpoint(path, state)


def test_read_checkpoint_meta_without_target(tmp_path):
    path = jaxabs.save_checkpoint(
        tmp_path / "c.msgpack", {"x": jnp.zeros(2)}, step=9, meta={"lr": 0.1, "name": "run"}
    )
    assert jaxabs.read_checkpoint_meta(path) == (9, {"lr": 0.1, "name": "run"})
    path.write_bytes(path.read_bytes()[:-3])
    with pytest.raises(ValueError, match="read_checkpoint_meta"):
        jaxabs.read_checkpoint_meta(path)


def test_run_chunked_keeps_extra_metric_axes():
    def chunk(s, n):  # two runs side by side: per-step metric [n, 2]
        return s + n, {
            "ret": jnp.stack([jnp.arange(n), -jnp.arange(n)], axis=1) + s,
            "lr": jnp.float32(0.5),
        }

    state, hist = jaxabs.run_chunked(
        jax.jit(chunk, static_argnums=1), 0, 5, chunk_size=3, verbose=False
    )
    assert hist["ret"].shape == (5, 2) and hist["lr"].shape == (5,)
    np.testing.assert_array_equal(hist["ret"][:, 0], [0, 1, 2, 3, 4])
    with pytest.raises(ValueError, match="one value per step"):
        jaxabs.run_chunked(
            lambda s, n: (s, {"x": jnp.zeros(n + 1)}), 0, 2, chunk_size=2, verbose=False
        )


def test_testing_helpers_check_their_arguments():
    from jaxabs import testing

    with pytest.raises(TypeError, match=r"check_jit_vmap: `fn` must be callable"):
        testing.check_jit_vmap(3, [(1,), (2,)])
    with pytest.raises(TypeError, match=r"check_jit_vmap: `args_list` must be a sequence of "
                       r"argument tuples"):
        testing.check_jit_vmap(lambda x: x, [1, 2])
    with pytest.raises(ValueError, match=r"`args_list` must be tuples of the same length, got "
                       r"lengths \[1, 2\]"):
        testing.check_jit_vmap(lambda x: x, [(1.0,), (1.0, 2.0)])
    with pytest.raises(TypeError, match=r"check_jit_vmap: `rtol` must be a real number"):
        testing.check_jit_vmap(lambda x: x, [(1.0,), (2.0,)], rtol="1e-5")
    with pytest.raises(TypeError, match=r"TraceCounter: `fn` must be callable"):
        testing.TraceCounter(None)
