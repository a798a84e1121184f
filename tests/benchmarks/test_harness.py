"""Tests of the benchmark harness (registry, CLI, JSON record, timing)."""

import json
import subprocess
import sys
from pathlib import Path

import jax.numpy as jnp
import numpy as np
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


def test_run_suite_records_where_the_time_went(tmp_path):
    import jax

    def fn(ctx):
        jax.jit(lambda x: jnp.sin(x) * 3)(jnp.ones(5)).block_until_ready()
        return {}

    rec = run_suite(Suite("clocked", fn, ""), quick=True, out_dir=tmp_path, verbose=False)
    t = rec["time"]
    assert t["compiles"] >= 1 and 0 < t["compile_s"] <= t["wall_s"]
    assert t["cpu_s"] > 0 and t["trace_s"] > 0 and t["lower_s"] > 0


def test_compile_clock_counts_only_while_entered():
    import jax

    from benchmarks._harness import CompileClock

    x = np.ones(7, np.float32)
    with CompileClock() as clock:
        jax.jit(lambda x: jnp.cos(x) - 1)(x).block_until_ready()
    n, compile_s = clock.compiles, clock.totals["compile_s"]
    assert n == 1 and compile_s > 0
    jax.jit(lambda x: jnp.tan(x) + 2)(x).block_until_ready()
    assert clock.compiles == n and clock.totals["compile_s"] == compile_s


def test_parallel_schedule_exclusive_first_then_longest():
    from benchmarks._parallel import schedule

    fake = {"a": Suite("a", None, "", cost=5), "b": Suite("b", None, "", cost=50),
            "t": Suite("t", None, "", exclusive=True, cost=1), "c": Suite("c", None, "", cost=20)}
    assert schedule(fake, Path("/nonexistent")) == (["t"], ["b", "c", "a"])


def test_parallel_schedule_prefers_the_last_runs_time(tmp_path):
    from benchmarks._parallel import schedule

    (tmp_path / "a.json").write_text(json.dumps({"suite": "a", "wall_s": 99.0}))
    fake = {"a": Suite("a", None, "", cost=5), "b": Suite("b", None, "", cost=50)}
    assert schedule(fake, tmp_path) == ([], ["a", "b"])


def test_run_parallel_runs_children_and_reports_failures(tmp_path, capsys):
    from benchmarks._parallel import run_parallel

    def command(name, *, out_dir, overrides, **_):
        code = (f"import json,sys; json.dump({{'suite': {name!r}, 'set': {list(overrides)!r}}}, "
                f"open({str(out_dir / (name + '.json'))!r}, 'w')); print('table of', {name!r});"
                f"sys.exit({1 if name == 'bad' else 0})")
        return [sys.executable, "-c", code]

    fake = {n: Suite(n, None, "", cost=c) for n, c in (("x", 3), ("bad", 2), ("y", 1))}
    records, failed = run_parallel(fake, jobs=2, quick=True, out_dir=tmp_path,
                                   compile_cache="off", quiet=True,
                                   overrides={"y": [("k", "v")]}, command=command)
    assert [r["suite"] for r in records] == ["x", "y"] and failed == ["bad"]
    assert records[1]["set"] == [["k", "v"]]  # each child gets its own settings
    out = capsys.readouterr()
    assert "table of x" in out.out and "table of y" in out.out
    assert "[bad] FAILED (exit 1)" in out.err
    assert (tmp_path / "logs" / "x.log").read_text().strip() == "table of x"
    with pytest.raises(ValueError, match="`jobs` must be an int >= 1, got 0"):
        run_parallel(fake, jobs=0, quick=True, out_dir=tmp_path, compile_cache="off",
                     quiet=True, overrides={})


def test_jobs_option():
    from benchmarks.__main__ import _jobs

    assert _jobs("3") == 3 and 1 <= _jobs("auto") <= 4
    for bad in ("0", "-2", "many"):
        with pytest.raises(ValueError, match="--jobs: expected a positive integer or 'auto'"):
            _jobs(bad)


def test_a_jobs_child_imports_only_its_suite_module():
    from benchmarks._parallel import _command
    from benchmarks._registry import load

    cmd = _command("bridge", quick=True, out_dir=Path("o"), compile_cache="off", quiet=False,
                   overrides=[("a", "1")], module="benchmarks.suites.bridge")
    assert cmd[1:] == ["-m", "benchmarks", "bridge", "--out", "o", "--compile-cache", "off",
                       "--suite-module", "benchmarks.suites.bridge", "--quick", "--set", "a=1"]
    assert load("benchmarks.suites.bridge")["bridge"].fn.__module__ == "benchmarks.suites.bridge"
    res = _cli("--suite-module", "benchmarks.suites.bridge", "bridge", "--help")
    assert res.returncode == 0 and "suite 'bridge' declares no settings" in res.stdout
