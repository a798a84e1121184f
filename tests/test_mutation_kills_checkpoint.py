"""Checkpoint fields a hand-made file may lack or get wrong, by exact message (issue 27)."""

import hashlib
import re

import numpy as np
import pytest
from flax import serialization

import jaxabs

TREE = {"w": np.ones(3, np.float32), "n": np.array(2, np.int32)}


def _forge(path, body, *, sha=None):
    """A checkpoint file whose body is `body` (bytes or anything else), checksummed."""
    raw = body if isinstance(body, bytes) else serialization.msgpack_serialize(body)
    digest = sha or hashlib.sha256(raw if isinstance(raw, bytes) else b"").hexdigest()
    outer = {"format": "jaxabs-checkpoint-1", "sha256": digest, "body": raw}
    path.write_bytes(serialization.msgpack_serialize(outer))
    return path


def test_a_payload_without_step_and_meta_reads_as_step_0_and_no_meta(tmp_path):
    path = _forge(tmp_path / "c.msgpack", {"tree": serialization.to_state_dict(TREE)})
    tree, step, meta = jaxabs.restore_checkpoint(path, TREE)
    assert (step, meta) == (0, {}) and jaxabs.read_checkpoint_meta(path) == (0, {})
    np.testing.assert_array_equal(tree["w"], TREE["w"])
    assert tree["n"].dtype == np.int32 and int(tree["n"]) == 2


def test_malformed_bodies_name_the_file_and_field(tmp_path):
    p = tmp_path / "c.msgpack"
    cases = [
        (b"\xc1", "field `body` is not msgpack"),                        # 0xc1: never used
        ({"step": 1}, "is not a jaxabs checkpoint (field `tree` missing)."),
        ({"step": 1, "tree": {"w": "x", "n": 2}, "meta": {}},
         "field `tree['w']` holds str, expected an array."),
    ]
    for body, msg in cases:
        path = _forge(p, body)
        with pytest.raises(ValueError, match=re.escape(f"restore_checkpoint: {path}") + ".*"
                           + re.escape(msg)):
            jaxabs.restore_checkpoint(path, TREE)
    outer = {"format": "jaxabs-checkpoint-1", "sha256": "0" * 64, "body": "text"}
    p.write_bytes(serialization.msgpack_serialize(outer))
    with pytest.raises(ValueError, match=re.escape(
            f"read_checkpoint_meta: {p}: field `body` must be bytes, got str.")):
        jaxabs.read_checkpoint_meta(p)


def test_save_and_latest_refuse_bad_meta_and_directories(tmp_path):
    p = tmp_path / "c.msgpack"
    with pytest.raises(TypeError, match=re.escape(
            "save_checkpoint: `meta` must be a dict or None, got list")):
        jaxabs.save_checkpoint(p, TREE, meta=[1])
    with pytest.raises(TypeError, match=re.escape(
            "save_checkpoint: `meta['a'][1]` must be JSON-like (str, int, float, bool, None, "
            "list, dict), got")):
        jaxabs.save_checkpoint(p, TREE, meta={"a": [1, object()]})
    assert not p.exists()
    jaxabs.save_checkpoint(p, TREE, meta={"a": [1, "x", None, {"b": 2.5}], "c": True})
    assert jaxabs.read_checkpoint_meta(p)[1] == {"a": [1, "x", None, {"b": 2.5}], "c": True}
    for bad in (3, ""):
        with pytest.raises(TypeError, match=re.escape(
                "latest_checkpoint: `directory` must be a directory path (str or "
                "os.PathLike), got")):
            jaxabs.latest_checkpoint(bad)


def test_a_bool_leaf_is_not_restored_into_a_number_and_back(tmp_path):
    msg = "the target expects {} (a cast between kinds, e.g. float into int, is refused)"
    path = jaxabs.save_checkpoint(tmp_path / "b.msgpack", {"x": np.array([True, False])})
    for dtype in (np.int32, np.float32):
        with pytest.raises(ValueError, match=re.escape("field `tree['x']` has dtype bool, "
                                                       + msg.format(np.dtype(dtype)))):
            jaxabs.restore_checkpoint(path, {"x": np.zeros(2, dtype)})
    path = jaxabs.save_checkpoint(tmp_path / "i.msgpack", {"x": np.array([1, 0], np.int32)})
    with pytest.raises(ValueError, match=re.escape("field `tree['x']` has dtype int32, "
                                                   + msg.format("bool"))):
        jaxabs.restore_checkpoint(path, {"x": np.zeros(2, bool)})
    tree, _, _ = jaxabs.restore_checkpoint(
        jaxabs.save_checkpoint(tmp_path / "b2.msgpack", {"x": np.array([True, False])}),
        {"x": np.zeros(2, bool)})
    assert tree["x"].dtype == np.bool_ and tree["x"].tolist() == [True, False]
