"""The shared validation layer `jaxabs._validate`: every check, its message and its refusals."""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxabs import _validate as v

W = "mod.fn"


def test_check_int_refuses_bool_float_str_and_checks_range():
    assert v.check_int(W, "n", 3) == 3
    assert v.check_int(W, "n", np.int64(4)) == 4
    assert v.check_int(W, "n", np.array(5)) == 5
    assert type(v.check_int(W, "n", np.int32(2))) is int
    with pytest.raises(TypeError, match=r"mod\.fn: `n` must be an int, not a bool, got bool True"):
        v.check_int(W, "n", True)
    with pytest.raises(TypeError, match=r"`n` must be an int \(a float is never truncated"):
        v.check_int(W, "n", 2.7)
    with pytest.raises(TypeError, match=r"`n` must be an int \(a float is never truncated"):
        v.check_int(W, "n", 100.0)
    with pytest.raises(TypeError, match=r"`n` must be an int, got str '100'"):
        v.check_int(W, "n", "100")
    with pytest.raises(TypeError, match="a scalar"):
        v.check_int(W, "n", np.array([1, 2]))
    with pytest.raises(ValueError, match=r"`n` must be an int >= 1, got int 0"):
        v.check_int(W, "n", 0, min=1)
    with pytest.raises(ValueError, match=r"`n` must be an int >= 0 and <= 9"):
        v.check_int(W, "n", 10, min=0, max=9)
    assert v.check_int(W, "n", None, allow_none=True) is None
    with pytest.raises(TypeError, match=r"`n` must be an int, got NoneType None\."):
        v.check_int(W, "n", None)


def test_check_float_refuses_nan_inf_bool_str_complex():
    assert v.check_float(W, "x", 1) == 1.0
    assert v.check_float(W, "x", np.float32(0.5)) == 0.5
    assert v.check_float(W, "x", jnp.array(0.25)) == 0.25
    with pytest.raises(TypeError, match=r"`x` must be a real number, got str '0.1'"):
        v.check_float(W, "x", "0.1")
    with pytest.raises(TypeError, match="not a bool"):
        v.check_float(W, "x", False)
    with pytest.raises(TypeError, match="not complex"):
        v.check_float(W, "x", 1 + 2j)
    with pytest.raises(ValueError, match=r"`x` must be a finite real number, got float nan"):
        v.check_float(W, "x", float("nan"))
    with pytest.raises(ValueError, match="finite"):
        v.check_float(W, "x", np.inf)
    assert v.check_float(W, "x", np.inf, finite=False) == np.inf
    with pytest.raises(ValueError, match="not NaN"):
        v.check_float(W, "x", np.nan, finite=False)
    with pytest.raises(ValueError, match=r"`x` must be a real number > 0, got float 0.0"):
        v.check_float(W, "x", 0.0, min=0, min_open=True)
    with pytest.raises(ValueError, match=r"< 1"):
        v.check_float(W, "x", 1.0, max=1, max_open=True)
    with pytest.raises(TypeError, match="concrete"):
        jax.jit(lambda x: v.check_float(W, "x", x))(1.0)


def test_check_bool_and_choice():
    assert v.check_bool(W, "b", np.bool_(True)) is True
    with pytest.raises(TypeError, match=r"`b` must be a bool \(True or False\), got int 1"):
        v.check_bool(W, "b", 1)
    assert v.check_choice(W, "m", "dp", ("dp", "hmm")) == "dp"
    with pytest.raises(ValueError, match=r"`m` must be one of 'dp', 'hmm', got str 'DP'"):
        v.check_choice(W, "m", "DP", ("dp", "hmm"))
    with pytest.raises(TypeError, match="one of 1, 2"):
        v.check_choice(W, "m", "1", (1, 2))
    with pytest.raises(TypeError, match=r"`m` must be one of 1, 2, got bool True\."):
        v.check_choice(W, "m", True, (1, 2))


def test_check_array_dtype_shape_empty_finite():
    x = np.ones((3, 2), np.float32)
    assert v.check_array(W, "x", x, shape=(None, 2)) is x
    assert v.check_array(W, "x", [[1, 2]], kind="int").dtype.kind == "i"
    with pytest.raises(TypeError, match=r"`x` must be a real array \(complex is never truncated"):
        v.check_array(W, "x", np.ones(3, np.complex64))
    with pytest.raises(TypeError, match="must be a float array, got dtype int64"):
        v.check_array(W, "x", np.arange(3), kind="float")
    with pytest.raises(TypeError, match="numeric"):
        v.check_array(W, "x", np.array(["a"]))
    with pytest.raises(TypeError, match="must be an array, got str"):
        v.check_array(W, "x", "1,2")
    with pytest.raises(TypeError, match="rectangular"):
        v.check_array(W, "x", [[1, 2], [3]])
    with pytest.raises(ValueError, match=r"`x` must be an array of shape \[\*, 3\], "
                       r"got shape \(3, 2\)"):
        v.check_array(W, "x", x, shape=(None, 3))
    with pytest.raises(ValueError, match=r"rank 1 or 3"):
        v.check_array(W, "x", x, ndim=(1, 3))
    with pytest.raises(ValueError, match=r"without zero-width axes, got shape \(5, 0\)"):
        v.check_array(W, "x", np.ones((5, 0)))
    assert v.check_array(W, "x", np.ones((5, 0)), allow_empty=True).shape == (5, 0)
    bad = x.copy()
    bad[1, 1] = np.nan
    bad[2, 0] = np.inf
    with pytest.raises(ValueError, match=r"finite \(no NaN or inf\), got 2 non-finite of 6 "
                       r"\(first at index \(1, 1\)\)"):
        v.check_array(W, "x", bad)
    assert v.check_array(W, "x", bad, finite=False) is bad
    # Under jit: shapes and dtypes are checked, values are not (they are unknown).
    out = jax.jit(lambda a: v.check_array(W, "x", a, shape=(3, 2)) * 2)(bad)
    assert out.shape == (3, 2)
    with pytest.raises(ValueError, match="shape"):
        jax.jit(lambda a: v.check_array(W, "x", a, shape=(2,)))(bad)


def test_check_same_length_names_all_arguments():
    assert v.check_same_length(W, a=np.ones(4), b=np.ones((4, 2))) == 4
    with pytest.raises(ValueError, match=r"mod\.fn: `a`, `b` must have the same length along "
                       r"axis 0, got `a` 4, `b` 3\."):
        v.check_same_length(W, a=np.ones(4), b=np.ones(3))


def test_check_int_fits_detects_overflow():
    assert v.check_int_fits(W, "a", np.array([1, -2], np.int64), np.int32).dtype == np.int32
    with pytest.raises(ValueError, match=r"integers in \[-2147483648, 2147483647\].*would wrap.*"
                       r"values in \[0, 4294967296\]"):
        v.check_int_fits(W, "a", np.array([0, 2**32], np.int64), np.int32)
    with pytest.raises(TypeError, match="integer array"):
        v.check_int_fits(W, "a", np.array([0.5]), np.int32)


def test_check_key_one_key_typed_or_raw():
    k = jax.random.key(0)
    assert v.check_key(W, "key", k) is k
    raw = jax.random.PRNGKey(0)
    assert v.check_key(W, "key", raw) is raw
    with pytest.raises(ValueError, match=r"`key` must be one PRNG key, not a batch of keys .*"
                       r"got keys of shape \(3,\)"):
        v.check_key(W, "key", jax.random.split(k, 3))
    with pytest.raises(ValueError, match=r"not a batch.*raw keys uint32\[4, 2\]"):
        v.check_key(W, "key", jax.random.split(raw, 4))
    with pytest.raises(TypeError, match=r"`key` must be a PRNG key \(jax.random.key\(seed\)\), "
                       r"got int 0"):
        v.check_key(W, "key", 0)
    with pytest.raises(TypeError, match=r"got float32\[2\]"):
        v.check_key(W, "key", jnp.zeros(2))
    jax.jit(lambda kk: jax.random.normal(v.check_key(W, "key", kk)))(k)  # traced keys pass


def test_check_shape_strict():
    assert v.check_shape(W, "s", (2, np.int64(3))) == (2, 3)
    assert v.check_shape(W, "s", []) == ()
    with pytest.raises(TypeError, match=r"`s` must be a shape tuple of ints.*got str '3'"):
        v.check_shape(W, "s", "3")
    with pytest.raises(TypeError, match=r"`s` must be a shape tuple"):
        v.check_shape(W, "s", 3)
    with pytest.raises(TypeError, match=r"`s\[0\]` must be an int \(a float is never"):
        v.check_shape(W, "s", (1.7,))
    with pytest.raises(ValueError, match=r"`s\[1\]` must be an int >= 0, got int -1"):
        v.check_shape(W, "s", (2, -1))
    with pytest.raises(ValueError, match=">= 1"):
        v.check_shape(W, "s", (0,), min_size=1)


def test_check_name_printable_reparseable_not_reserved():
    assert v.check_name(W, "a", "go_left") == "go_left"
    for bad in ["a b", "", "1x", "tab\t", "x-y", "é\n"]:
        with pytest.raises(ValueError, match=r"`a` must be a (non-empty )?name"):
            v.check_name(W, "a", bad)
    with pytest.raises(ValueError, match="not reserved, got str 'do'"):
        v.check_name(W, "a", "do", reserved={"do", "if"})
    with pytest.raises(TypeError, match="a str name"):
        v.check_name(W, "a", 3)
    with pytest.raises(ValueError, match="at most 64 characters, got 65 characters"):
        v.check_name(W, "a", "x" * 65)
    assert v.check_name(W, "a", "x-y", pattern=r"[a-z-]+") == "x-y"
    assert v.check_names(W, "acts", ["l", "r"]) == ("l", "r")
    with pytest.raises(ValueError, match=r"`acts\[1\]`"):
        v.check_names(W, "acts", ["l", "a b"])
    with pytest.raises(ValueError, match=r"distinct names, got repeated \['l'\]"):
        v.check_names(W, "acts", ["l", "l"])
    with pytest.raises(TypeError, match="a sequence of names"):
        v.check_names(W, "acts", "lr")
    with pytest.raises(ValueError, match="non-empty"):
        v.check_names(W, "acts", [])


def test_check_checkpoint_dir(tmp_path):
    d = tmp_path / "a" / "b"
    assert v.check_checkpoint_dir(W, "checkpoint_dir", str(d)) == d and d.is_dir()
    assert list(d.iterdir()) == []  # the write test leaves nothing behind
    f = tmp_path / "file"
    f.write_text("x")
    with pytest.raises(ValueError, match=r"`checkpoint_dir` must be a directory, got .*file'"
                       r", which is an existing file"):
        v.check_checkpoint_dir(W, "checkpoint_dir", f)
    with pytest.raises(ValueError, match="a directory that can be created"):
        v.check_checkpoint_dir(W, "checkpoint_dir", f / "sub")
    with pytest.raises(TypeError, match="a directory path"):
        v.check_checkpoint_dir(W, "checkpoint_dir", 3)
    with pytest.raises(TypeError, match="a directory path"):
        v.check_checkpoint_dir(W, "checkpoint_dir", "")
    assert v.check_checkpoint_dir(W, "checkpoint_dir", None) is None
    with pytest.raises(ValueError, match="an existing directory"):
        v.check_checkpoint_dir(W, "checkpoint_dir", tmp_path / "nope", create=False)


def test_messages_are_bounded():
    with pytest.raises(ValueError) as e:
        v.check_name(W, "a", "b c" * 10_000, max_length=10**6)
    assert len(str(e.value)) <= v.MAX_MESSAGE
    with pytest.raises(ValueError) as e:
        v.check_same_length(W, **{f"a{i}" * 20: np.ones(i + 1) for i in range(100)})
    assert len(str(e.value)) <= v.MAX_MESSAGE and " ... " in str(e.value)


def test_check_shapes_wraps_chex_and_works_under_jit():
    v.check_shapes(W, x=(np.ones((2, 3)), (2, None)))
    with pytest.raises(ValueError, match=r"`x` must be an array of shape \[2, \*, 4\], "
                       r"got shape \(2, 3\)"):
        v.check_shapes(W, x=(np.ones((2, 3)), (2, None, 4)))
    with pytest.raises(ValueError, match=r"`y` must be an array of shape \[\.\.\., 5\]"):
        jax.jit(lambda a: v.check_shapes(W, y=(a, (..., 5))))(jnp.ones((2, 3)))


def test_all_finite_and_checked_under_jit():
    import chex

    f = jax.jit(lambda t: v.all_finite(t))
    assert bool(f({"a": jnp.ones(2), "i": jnp.arange(3)}))
    assert not bool(f({"a": jnp.array([1.0, jnp.inf]), "i": jnp.arange(3)}))

    def g(x):
        chex.assert_tree_all_finite(x)
        return x * 2

    safe = v.checked(jax.jit(g), "mod.g")
    np.testing.assert_allclose(safe(jnp.ones(2)), [2.0, 2.0])
    with pytest.raises(ValueError, match=r"mod\.g: .*non-finite"):
        safe(jnp.array([1.0, jnp.nan]))


# Fingerprints -------------------------------------------------------------------------


def _adder(c):
    return lambda x: x + c


def test_fingerprint_tells_lambdas_apart_by_content():
    fa, fb = (lambda x: x + 1), (lambda x: x + 2)
    assert fa.__qualname__ == fb.__qualname__
    assert v.fingerprint(fa) != v.fingerprint(fb)  # constants differ
    assert v.fingerprint(_adder(1)) == v.fingerprint(_adder(1))  # same content, new objects
    assert v.fingerprint(_adder(1)) != v.fingerprint(_adder(2))  # closure values differ
    assert v.fingerprint(_adder(np.ones(2))) != v.fingerprint(_adder(np.zeros(2)))

    def d1(x, s=1.0):
        return x * s

    def d2(x, s=2.0):
        return x * s

    assert v.fingerprint(d1) != v.fingerprint(d2)  # defaults differ
    assert v.fingerprint(jax.jit(fa)) != v.fingerprint(jax.jit(fb))  # through jit
    assert v.fingerprint(functools.partial(d1, s=3)) != v.fingerprint(functools.partial(d1, s=4))
    # Nested functions (code objects in constants) and dict order.
    assert v.fingerprint({"a": 1, "b": 2}) == v.fingerprint({"b": 2, "a": 1})
    assert v.fingerprint((1, 2)) != v.fingerprint([1, 2])
    assert v.fingerprint(np.float32(1)) != v.fingerprint(np.float64(1))
    assert v.fingerprint(jax.random.key(0)) != v.fingerprint(jax.random.key(1))


SCALE = 2.0


def _uses_global(x):
    return x * SCALE


def test_fingerprint_follows_globals_and_handles_recursion(monkeypatch):
    before = v.fingerprint(_uses_global)
    monkeypatch.setitem(globals(), "SCALE", 3.0)
    assert v.fingerprint(_uses_global) != before

    def fact(n):
        return 1 if n <= 1 else n * fact(n - 1)

    assert len(v.fingerprint(fact)) == 64


def test_fingerprint_refuses_what_has_no_content(tmp_path):
    gen = (i for i in range(3))
    with pytest.raises(v.FingerprintError, match=r"where\.x: cannot fingerprint .*generator.*"
                       "Resuming from a checkpoint is refused"):
        v.fingerprint(lambda: next(gen), where="where.x")
    with open(tmp_path / "f", "w") as fh, pytest.raises(TypeError, match="TextIOWrapper"):
        v.fingerprint({"file": fh})
    with pytest.raises(v.FingerprintError, match="object arrays"):
        v.fingerprint(np.array([object()]))
    with pytest.raises(v.FingerprintError, match="traced"):
        jax.jit(lambda x: v.fingerprint(x) and x)(1.0)


def test_check_array_knows_ml_dtypes():
    x = jnp.ones((2, 2), jnp.bfloat16)
    assert v.check_array(W, "x", x, kind="float") is x
    with pytest.raises(ValueError, match="finite"):
        v.check_array(W, "x", jnp.array([1.0, jnp.nan], jnp.bfloat16))
    with pytest.raises(TypeError, match="must be a float array, got dtype int4"):
        v.check_array(W, "x", jnp.ones(2, jnp.int4), kind="float")
