"""Checkpoints you can trust (issue 24): every field validated with file and field named,
no cast between dtype kinds, stray and temporary files, negative steps."""

from __future__ import annotations

import hashlib
import os
import time

import numpy as np
import pytest
from flax import serialization

import jaxabs


def _forge(path, body_dict, *, fmt="jaxabs-checkpoint-1"):
    """A hand-edited checkpoint with a valid checksum (what a user editing one produces)."""
    body = serialization.msgpack_serialize(body_dict)
    outer = {"format": fmt, "sha256": hashlib.sha256(body).hexdigest(), "body": body}
    path.write_bytes(serialization.msgpack_serialize(outer))
    return path


TREE = {"w": np.ones(3, np.float32), "n": np.array(2, np.int32)}


@pytest.mark.parametrize("field,value,match", [
    ("step", -5, r"field `step` must be an int >= 0, got int -5"),
    ("step", "7", r"field `step` must be an int >= 0, got str '7'"),
    ("step", True, r"field `step` must be an int >= 0, got bool True"),
    ("step", 2.5, r"field `step` must be an int >= 0, got float 2.5"),
    ("meta", [1, 2], r"field `meta` must be a dict, got list"),
    ("tree", "x", r"field `tree` must be a state dict, got str"),
])
def test_hand_edited_fields_name_file_and_field(tmp_path, field, value, match):
    body = {"step": 1, "tree": serialization.to_state_dict(TREE), "meta": {}}
    body[field] = value
    path = _forge(tmp_path / "ckpt_1.msgpack", body)
    with pytest.raises(ValueError, match=str(path).replace(".", r"\.") + ": " + match):
        jaxabs.restore_checkpoint(path, TREE)
    if field != "tree":
        with pytest.raises(ValueError, match=match):
            jaxabs.read_checkpoint_meta(path)


def test_float_leaf_into_int_target_is_refused(tmp_path):
    bad = dict(TREE, n=np.array(2.7, np.float32))
    path = jaxabs.save_checkpoint(tmp_path / "c.msgpack", bad)
    with pytest.raises(ValueError, match=r"field `tree\['n'\]` has dtype float32, the target "
                       r"expects int32 \(a cast between kinds"):
        jaxabs.restore_checkpoint(path, TREE)
    wide = jaxabs.save_checkpoint(tmp_path / "d.msgpack", dict(TREE, n=np.array(2**40)))
    with pytest.raises(ValueError, match=r"field `tree\['n'\]` has values in \[1099511627776"):
        jaxabs.restore_checkpoint(wide, TREE)
    ok, step, _ = jaxabs.restore_checkpoint(
        jaxabs.save_checkpoint(tmp_path / "e.msgpack", dict(TREE, w=np.ones(3)), step=4), TREE)
    assert ok["w"].dtype == np.float32 and step == 4  # float64 -> float32 is the same kind


def test_save_refuses_bad_step_meta_and_paths(tmp_path):
    with pytest.raises(ValueError, match=r"save_checkpoint: `step` must be an int >= 0"):
        jaxabs.save_checkpoint(tmp_path / "c.msgpack", TREE, step=-1)
    with pytest.raises(TypeError, match=r"`step` must be an int \(a float"):
        jaxabs.save_checkpoint(tmp_path / "c.msgpack", TREE, step=1.5)
    with pytest.raises(TypeError, match=r"`meta\['f'\]` must be JSON-like"):
        jaxabs.save_checkpoint(tmp_path / "c.msgpack", TREE, meta={"f": object()})
    with pytest.raises(TypeError, match=r"`meta` must be a dict with str keys, got key int 1"):
        jaxabs.save_checkpoint(tmp_path / "c.msgpack", TREE, meta={1: 2})
    with pytest.raises(ValueError, match="an existing directory"):
        jaxabs.save_checkpoint(tmp_path, TREE)
    (tmp_path / "file").write_text("x")
    with pytest.raises(ValueError, match=r"`path` must be a path inside a directory, got .*"
                       r"whose parent .*file' is a file"):
        jaxabs.save_checkpoint(tmp_path / "file" / "sub" / "c.msgpack", TREE)
    with pytest.raises(TypeError, match="`path` must be a file path"):
        jaxabs.save_checkpoint(3, TREE)
    with pytest.raises(ValueError, match="is a directory, not a checkpoint"):
        jaxabs.restore_checkpoint(tmp_path, TREE)


def test_latest_checkpoint_ignores_stray_files(tmp_path):
    for name in ["ckpt_3.msgpack", "ckpt_12.msgpack"]:
        jaxabs.save_checkpoint(tmp_path / name, TREE)
    for stray in ["ckpt_²³.msgpack", "ckpt_٣٤.msgpack", "ckpt_99.msgpack.bak", "ckpt_-4.msgpack",
                  "ckpt_.msgpack", "ckpt_7x.msgpack", "notes.txt", "ckpt_50.msgpack.abc.tmp"]:
        (tmp_path / stray).write_text("junk")
    (tmp_path / "ckpt_1000.msgpack").mkdir()  # a folder with a checkpoint's name
    assert jaxabs.latest_checkpoint(tmp_path).name == "ckpt_12.msgpack"
    assert jaxabs.latest_checkpoint(tmp_path / "missing") is None
    with pytest.raises(ValueError, match=r"latest_checkpoint: `directory` must be a directory"):
        jaxabs.latest_checkpoint(tmp_path / "notes.txt")
    with pytest.raises(TypeError, match="`prefix` must be a str"):
        jaxabs.latest_checkpoint(tmp_path, prefix=3)


def test_orphan_temporary_files_are_cleaned(tmp_path):
    mine = tmp_path / "ckpt_5.msgpack.abc123.tmp"  # an interrupted save of the same file
    old = tmp_path / "ckpt_2.msgpack.def456.tmp"  # an old interrupted save of another
    fresh = tmp_path / "ckpt_9.msgpack.ghi789.tmp"  # maybe a concurrent save: kept
    other = tmp_path / "user.tmp"  # not ours
    for p in (mine, old, fresh, other):
        p.write_bytes(b"partial")
    long_ago = time.time() - 3600
    os.utime(old, (long_ago, long_ago))
    os.utime(other, (long_ago, long_ago))
    jaxabs.save_checkpoint(tmp_path / "ckpt_5.msgpack", TREE, step=5)
    left = sorted(p.name for p in tmp_path.iterdir())
    assert left == ["ckpt_5.msgpack", "ckpt_9.msgpack.ghi789.tmp", "user.tmp"]


def test_directory_is_fsynced_after_the_rename(tmp_path, monkeypatch):
    synced = []
    real_fsync = os.fsync

    def spy(fd):
        synced.append(os.path.isdir(f"/proc/self/fd/{fd}") if os.path.exists("/proc/self/fd")
                      else True)
        return real_fsync(fd)

    monkeypatch.setattr(os, "fsync", spy)
    jaxabs.save_checkpoint(tmp_path / "c.msgpack", TREE)
    assert synced == [False, True]  # the file, then its directory
