"""Tests of the benchmark harness (registry, CLI, JSON record, timing)."""

import json
import subprocess
import sys
from pathlib import Path

import jax.numpy as jnp
import pytest

from benchmarks import format_table, time_jitted
from benchmarks.__main__ import main
from benchmarks._harness import run_suite
from benchmarks._registry import Suite, get, suites

ROOT = Path(__file__).resolve().parents[2]


def _cli(*args):
    return subprocess.run(
        [sys.executable, "-m", "benchmarks", *args],
        capture_output=True,
        text=True,
        cwd=ROOT,
        timeout=300,
    )


def test_registry_has_bridge_and_unknown_is_clear():
    assert "bridge" in suites()
    with pytest.raises(KeyError, match="unknown benchmark suite 'nope'"):
        get("nope")


def test_cli_help_list_and_unknown(capsys):
    res = _cli("--help")  # the `python -m benchmarks` entry point itself
    assert res.returncode == 0 and "quick" in res.stdout and "bridge" in res.stdout
    assert main(["list"]) == 0  # the rest in-process (each subprocess re-imports every suite)
    out = capsys.readouterr().out
    assert out.splitlines()[0].split()[0] in suites()
    assert any(line.startswith("bridge") for line in out.splitlines())
    assert main(["no-such-suite"]) == 2
    assert "unknown suite 'no-such-suite'" in capsys.readouterr().err


def test_run_suite_writes_record_with_environment(tmp_path, capsys):
    def fn(ctx):
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        fig, ax = plt.subplots()
        ax.plot([0, 1], [1, 0])
        ctx.savefig(fig, "line")
        _, t = ctx.time_jitted(lambda x: x * 2, jnp.ones(3), repeats=1, min_time=0.0)
        return {
            "table": [{"a": 1, "b": 0.5}],
            "tables": {"sweep": [{"noise": 0.1, "acc": 0.9}]},
            "metrics": {"m": 2.0},
            "timings": {"f": t},
        }

    record = run_suite(
        Suite("dummy", fn, "a test suite"), quick=True, out_dir=tmp_path, verbose=False
    )
    data = json.loads((tmp_path / "dummy.json").read_text())
    assert data == json.loads(json.dumps(record))
    for k in ("jax", "jaxlib", "device_kind", "device_count", "cpu_count", "git_commit"):
        assert data["environment"][k] not in ("", None)
    assert data["timings"]["f"]["compile_s"] > 0 and data["timings"]["f"]["run_s"] > 0
    assert (tmp_path / "dummy_line.png").stat().st_size > 1000
    assert data["plots"] == ["dummy_line.png"]
    out = capsys.readouterr().out
    assert "| a | b   |" in out and "m: 2" in out
    assert "### sweep" in out and data["tables"]["sweep"] == [{"noise": 0.1, "acc": 0.9}]


def test_run_suite_rejects_unknown_keys(tmp_path):
    with pytest.raises(ValueError, match="unknown keys"):
        run_suite(
            Suite("bad", lambda ctx: {"metrix": {}}, ""),
            quick=True,
            out_dir=tmp_path,
            verbose=False,
        )


def test_time_jitted_returns_output_and_separates_compile():
    out, t = time_jitted(lambda x: x + 1, jnp.zeros(2), repeats=2, min_time=0.0)
    assert out.tolist() == [1.0, 1.0]
    assert set(t) == {"compile_s", "run_s", "runs"} and t["runs"] >= 2


def test_format_table():
    text = format_table([{"x": 1, "y": 1234567.0}, {"x": 22, "z": "s"}])
    lines = text.splitlines()
    assert lines[0].split("|")[1:4] == [" x  ", " y         ", " z "]
    assert "1.235e+06" in text and len(lines) == 4


def test_a_suite_module_that_fails_to_import_is_reported_not_fatal(tmp_path):
    # A copy of the harness with one extra suite module that cannot be imported.
    import shutil

    pkg = tmp_path / "benchmarks"
    shutil.copytree(ROOT / "benchmarks", pkg, ignore=shutil.ignore_patterns("__pycache__"))
    for f in (pkg / "suites").glob("*.py"):
        if f.name not in ("__init__.py", "bridge.py"):
            f.unlink()
    (pkg / "suites" / "needs_missing.py").write_text("import not_a_real_module_xyz\n")
    res = subprocess.run(
        [sys.executable, "-m", "benchmarks", "list"],
        capture_output=True,
        text=True,
        cwd=tmp_path,
        timeout=300,
    )
    assert res.returncode == 0, res.stderr
    assert res.stdout.startswith("bridge")
    assert "(needs_missing)" in res.stdout and "not_a_real_module_xyz" in res.stdout
