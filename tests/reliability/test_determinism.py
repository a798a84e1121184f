"""Same key -> bitwise-identical results; eager == jit; 4 fake CPU devices == 1 device (issue 9).

`pc.train`'s same-key check is in `test_resume.py` (a training subprocess and this process
must agree bitwise, which also saves a second compile here).

The 4-device run is a subprocess (`XLA_FLAGS=--xla_force_host_platform_device_count=4` must be
set before jax starts) launched when this module's first test starts, so it overlaps with the
in-process tests.
"""

import numpy as np
import pytest

from benchmarks.suites import _reliability_runs as _runs
from jaxabs.pimachine import _optimise

_launch = _runs.launch_four_devices


@pytest.fixture(scope="module")
def four_devices(tmp_path_factory):
    out = tmp_path_factory.mktemp("four") / "runs.npz"
    proc = _launch(out)

    def result():
        log, _ = proc.communicate(timeout=300)
        assert proc.returncode == 0, log[-3000:]
        return dict(np.load(out))

    yield result
    if proc.poll() is None:
        proc.kill()
        proc.wait()


@pytest.fixture(scope="module")
def induce_ref():
    return _runs.induce_with_batch(0)


def _assert_same(a: dict, b: dict):
    assert a.keys() == b.keys()
    for k in a:
        np.testing.assert_array_equal(a[k], b[k], err_msg=k)


def test_induce_same_key_bitwise(four_devices, induce_ref):
    first, _ = induce_ref
    _assert_same(first, _runs.induce_run(0))
    assert first["induce_program"].item().startswith("(accel (+ (* -4.0")
    other = _runs.induce_run(1)  # the key is used: another key, other optimised parameters
    assert not np.array_equal(other["induce_best_loss"], first["induce_best_loss"])


def test_optimiser_batch_eager_equals_jit(induce_ref):
    """Losses and emitted actions of a real candidate batch: jitted == called without jit."""
    (loss_j, out_j), (loss_e, out_e) = _runs.eager_vs_jit_batch(induce_ref[1])
    np.testing.assert_allclose(np.asarray(loss_e), np.asarray(loss_j), rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(np.asarray(out_e), np.asarray(out_j), rtol=1e-5, atol=1e-6)
    assert np.all(np.isfinite(np.asarray(loss_j))) and np.ptp(np.asarray(loss_j)) > 0


@pytest.mark.parametrize("method", ["is", pytest.param("dp", marks=pytest.mark.slow)])
def test_infer_segments_same_key_bitwise(method):
    a = _runs.segments_run(0, method=method)
    _assert_same(a, _runs.segments_run(0, method=method))
    np.testing.assert_array_equal(a[f"seg_{method}_cuts"][[0, -1]], [0, 30])
    if method == "is":
        b = _runs.segments_run(1, method=method)
        assert not np.array_equal(a["seg_is_log_weights"], b["seg_is_log_weights"])


@pytest.mark.slow  # ~25 s; tests/infer and tests/test_utilities cover sharding by default
def test_four_devices_match_one(four_devices, induce_ref):
    four = four_devices()
    assert int(four["device_count"]) == 4 and int(four["opt_sharded_devices"]) == 4
    # sharded over 4 devices vs one device, in the same process
    np.testing.assert_allclose(four["opt_sharded_loss"], four["opt_single_loss"], rtol=1e-5,
                               atol=1e-6)
    np.testing.assert_allclose(four["opt_sharded_params"], four["opt_single_params"],
                               rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(four["is_sharded_log_weights"], four["is_single_log_weights"],
                               rtol=1e-6, atol=1e-6)
    # a 4-device process vs this 1-device process (the same first candidate batch)
    tape, params, vidx, newp, tr, cfg = induce_ref[1]
    here = _optimise.optimise(tape, params, vidx, newp, tr, cfg=cfg)
    np.testing.assert_allclose(four["opt_single_loss"], np.asarray(here.loss), rtol=1e-5,
                               atol=1e-6)


@pytest.mark.slow
def test_four_devices_full_match_one(tmp_path):
    """The full set, training and IS segmentation included, in a 4-device process."""
    out = tmp_path / "runs.npz"
    proc = _launch(out, "--full")
    log, _ = proc.communicate(timeout=600)
    assert proc.returncode == 0, log[-3000:]
    four = dict(np.load(out))
    assert four["induce_program"] == _runs.induce_run(0)["induce_program"]
    np.testing.assert_allclose(four["train_params"], _runs.train_run_cached(0)["train_params"],
                               rtol=1e-5, atol=1e-6)
    seg = _runs.segments_run(method="is", num_plans=2)
    np.testing.assert_array_equal(four["seg_is_cuts"], seg["seg_is_cuts"])
    np.testing.assert_allclose(four["seg_is_log_weights"], seg["seg_is_log_weights"],
                               rtol=1e-5, atol=1e-5)
