"""`host_program`'s `name` check and `host_program_errors`' translation, by exact message
(issue 27)."""

import re

import jax
import jax.numpy as jnp
import pytest

import jaxabs


def test_name_must_be_a_non_empty_printable_str_or_none():
    ok = jaxabs.host_program(lambda s: s, (1,), jnp.float32, name="ok name")
    assert ok.name == "ok name"
    assert jaxabs.host_program(len, (1,), jnp.float32).name == "len"   # default: fn.__name__
    for bad in ("", "a\nb", 3):
        with pytest.raises(TypeError, match=re.escape(
                "host_program: `name` must be a non-empty printable str or None, got")):
            jaxabs.host_program(lambda s: s, (1,), jnp.float32, name=bad)


def test_host_program_errors_translates_only_marked_runtime_errors():
    # the text after the last marker, up to the end of its line, is the HostProgramError
    marked = jax.errors.JaxRuntimeError(
        "INTERNAL: CpuCallback error: HostProgramError: first\n"
        "HostProgramError: host program 'f' raised KeyError: 'x' (call 2)\ntraceback ...")
    with pytest.raises(jaxabs.HostProgramError) as e:
        with jaxabs.host_program_errors():
            raise marked
    assert str(e.value) == "host program 'f' raised KeyError: 'x' (call 2)"
    assert e.value.__cause__ is marked
    other = jax.errors.JaxRuntimeError("RESOURCE_EXHAUSTED: out of memory")
    with pytest.raises(jax.errors.JaxRuntimeError) as e:
        with jaxabs.host_program_errors():
            raise other
    assert e.value is other and not isinstance(e.value, jaxabs.HostProgramError)
    with pytest.raises(KeyError):    # errors of other types pass through untouched
        with jaxabs.host_program_errors():
            raise KeyError("k")
