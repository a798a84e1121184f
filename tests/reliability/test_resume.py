"""Kill-and-resume of `pc.train`; corrupted checkpoints are refused; faults keep the last good
checkpoint (issue 9).

`pm.induce` has no checkpointing (its state is a Python priority queue of ASTs), so only
`pc.train` is killed and resumed here.
"""

import re
import shutil
import signal

import jax
import numpy as np
import pytest

import jaxabs
from benchmarks.suites import _reliability_runs as _runs
from jaxabs import perceptor as pc

_steps = _runs.checkpoint_steps


@pytest.fixture(scope="module")
def killed_run(tmp_path_factory):
    """A `pc.train` subprocess (3 updates, a checkpoint after each, 3 s pause after each),
    SIGKILLed as soon as its first checkpoint is on disk."""
    ckpt = tmp_path_factory.mktemp("killed") / "ckpt"
    proc = _runs.launch_killable_training(ckpt, pause_s=3.0)
    _runs.train_run_cached(0)  # the uninterrupted reference, while the child compiles
    return ckpt, _runs.kill_after_first_checkpoint(proc, ckpt)


def test_sigkill_then_resume_equals_uninterrupted(killed_run):
    ckpt, rc = killed_run
    assert rc == -signal.SIGKILL
    done = _steps(ckpt)
    assert done[-1] in (1, 2)  # killed mid-way
    assert not list(ckpt.glob("*.tmp"))  # atomic writes leave no partial files
    resumed = _runs.train_run(0, checkpoint_dir=str(ckpt), checkpoint_every=1)
    ref = _runs.train_run_cached(0)
    np.testing.assert_array_equal(resumed["train_params"], ref["train_params"])
    np.testing.assert_array_equal(resumed["train_key"], ref["train_key"])
    # this call's history covers only the iterations after the checkpoint
    np.testing.assert_array_equal(resumed["train_loss"], ref["train_loss"][done[-1]:])
    assert _steps(ckpt)[-1] == 3


def test_train_same_key_bitwise_across_processes(killed_run):
    """The killed subprocess's checkpoint after update 1 == this process's update 1, bitwise;
    another key gives other parameters."""
    ckpt, _ = killed_run
    env, sym, cfg = pc.envs.CartPoleTwin(), pc.GaussianSymbols(4), _runs.tiny_train_config()
    target = pc.init(env, sym, key=jax.random.key(0), config=cfg)
    state, step, _ = jaxabs.restore_checkpoint(ckpt / "ckpt_1.msgpack", target)
    assert step == 1
    ref = _runs.train_run_cached(0)["train_params_steps"]
    np.testing.assert_array_equal(_runs.flat_params(state.params), ref[0])
    assert not np.array_equal(ref[0], ref[1])  # the updates move the parameters
    other = pc.init(env, sym, key=jax.random.key(1), config=cfg)
    assert not np.array_equal(_runs.flat_params(other.params),
                              _runs.flat_params(target.params))


@pytest.mark.parametrize("damage", ["truncate", "flip"])
def test_damaged_latest_checkpoint_is_refused(killed_run, tmp_path, damage):
    src, _ = killed_run
    ckpt = tmp_path / "ckpt"
    shutil.copytree(src, ckpt)
    latest = ckpt / f"ckpt_{_steps(ckpt)[-1]}.msgpack"
    data = bytearray(latest.read_bytes())
    if damage == "truncate":
        data = data[: len(data) // 2]
    else:
        data[len(data) // 2] ^= 0x55
    latest.write_bytes(bytes(data))
    with pytest.raises(ValueError, match=re.escape(latest.name) + r".*(not a valid|corrupted)"):
        _runs.train_run(0, checkpoint_dir=str(ckpt), checkpoint_every=1)
    assert latest.read_bytes() == bytes(data)  # refused, not overwritten


@pytest.mark.slow
def test_faulty_host_program_keeps_last_good_checkpoint(tmp_path):
    """A host program that raises on its 9th call (update 2 of 3, 5 steps each): a clear error
    naming the program, and the checkpoint of update 1 stays loadable."""
    message, steps = _runs.host_fault_in_training(tmp_path)
    assert "'flaky-lqr' raised RuntimeError: sensor dropout" in message
    assert steps == [1]
    cfg = _runs.tiny_train_config()
    state = pc.init(pc.envs.CartPoleTwin(), pc.GaussianSymbols(4), key=jax.random.key(0),
                    config=cfg)
    _, step, _ = jaxabs.restore_checkpoint(tmp_path / "ckpt_1.msgpack", state)
    assert step == 1
