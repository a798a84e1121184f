"""Suite settings: `--set key=value` parsed to the declared type, unknown keys refused, recorded."""

import json

import pytest

from benchmarks.__main__ import main
from benchmarks._harness import run_suite
from benchmarks._registry import Suite
from benchmarks._settings import Setting, describe, parse_assignments, resolve

DECLARED = {"iters": Setting(10, 300, "iterations"), "lr": Setting(3e-3, 1e-3, "step size"),
            "plots": Setting(True, True), "methods": Setting("a,b", "a,b,c")}


def test_resolve_takes_the_mode_defaults_and_types_the_overrides():
    assert dict(resolve("s", DECLARED, quick=True)) == {"iters": 10, "lr": 3e-3, "plots": True,
                                                        "methods": "a,b"}
    got = resolve("s", DECLARED, quick=False,
                  overrides=[("iters", "42"), ("lr", "1e-2"), ("plots", "no"), ("methods", "c")])
    assert dict(got) == {"iters": 42, "lr": 1e-2, "plots": False, "methods": "c"}
    assert type(got["iters"]) is int and type(got["lr"]) is float
    with pytest.raises(TypeError):
        got["iters"] = 1  # read-only: a suite cannot change what was recorded


@pytest.mark.parametrize("key,value,message", [
    ("iterz", "1", "benchmark suite 's' has no setting 'iterz' (its settings: iters, lr,"),
    ("iters", "2.7", "setting 'iters' expects an integer, got '2.7'"),
    ("iters", "", "setting 'iters' is empty"),
    ("lr", "fast", "setting 'lr' expects a number, got 'fast'"),
    ("lr", "nan", "setting 'lr' expects a finite number"),
    ("plots", "maybe", "setting 'plots' expects true/false, got 'maybe'"),
])
def test_bad_overrides_name_the_suite_and_the_key(key, value, message):
    with pytest.raises(ValueError) as e:
        resolve("s", DECLARED, quick=True, overrides=[(key, value)])
    assert message in str(e.value)


def test_assignments_need_an_equals_sign_and_a_key():
    assert parse_assignments(["a=1", "s.b=x=y", "c="]) == [("a", "1"), ("s.b", "x=y"), ("c", "")]
    for bad in ("a", "=1"):
        with pytest.raises(ValueError, match="--set expects key=value"):
            parse_assignments([bad])


def test_setting_defaults_must_share_one_simple_type():
    with pytest.raises(TypeError, match="same type"):
        Setting(1, 2.0)
    with pytest.raises(TypeError, match="same type"):
        Setting([1], [2])


def test_describe_lists_type_and_both_defaults():
    text = describe("s", DECLARED)
    line = next(ln for ln in text.splitlines() if ln.strip().startswith("iters"))
    assert line.split()[:4] == ["iters", "int", "10", "300"] and "iterations" in line


def test_run_suite_records_the_resolved_settings(tmp_path, capsys):
    seen = {}

    def fn(ctx):
        seen.update(ctx.settings)
        return {"metrics": {"iters": ctx.settings["iters"]}}

    suite = Suite("toy", fn, "a toy suite", settings=DECLARED)
    rec = run_suite(suite, quick=True, out_dir=tmp_path, verbose=False,
                    overrides=[("iters", "7")])
    assert seen["iters"] == 7 and rec["settings"]["iters"] == 7
    saved = json.loads((tmp_path / "toy.json").read_text())
    assert saved["settings"] == {"iters": 7, "lr": 3e-3, "plots": True, "methods": "a,b"}
    with pytest.raises(ValueError, match="no setting 'nope'"):
        run_suite(suite, quick=True, out_dir=tmp_path, verbose=False, overrides=[("nope", "1")])


def test_cli_refuses_unknown_settings_before_running(capsys, tmp_path):
    assert main(["bridge", "--quick", "--out", str(tmp_path), "--set", "no_such_key=1"]) == 2
    err = capsys.readouterr().err
    assert "benchmark suite 'bridge' has no setting 'no_such_key'" in err
    assert not list(tmp_path.iterdir())  # nothing ran
    assert main(["quick", "--out", str(tmp_path), "--set", "iters=3"]) == 2
    assert "several suites run; name the setting as suite.iters" in capsys.readouterr().err
    assert main(["quick", "--out", str(tmp_path), "--set", "nosuite.iters=3"]) == 2
    assert "no suite 'nosuite' in this run" in capsys.readouterr().err
    assert main(["bridge", "--seeds", "3", "--out", str(tmp_path)]) == 2
    assert "has no setting 'seeds'" in capsys.readouterr().err


def test_cli_suite_help_prints_its_settings(capsys):
    assert main(["bridge", "--help"]) == 0
    assert "bridge" in capsys.readouterr().out
    assert main(["--help"]) == 0
    assert "--set KEY=VALUE" in capsys.readouterr().out


def test_report_embeds_every_suite_table_and_plot(tmp_path):
    import base64

    from benchmarks._report import write_report

    png = base64.b64decode("iVBORw0KGgoAAAANSUhEUgAAAAEAAAABCAYAAAAfFcSJAAAADUlEQVR42mP8z8BQ"
                           "DwAEhQGAhKmMIQAAAABJRU5ErkJggg==")
    (tmp_path / "toy_curve.png").write_bytes(png)
    rec = {"suite": "toy", "description": "a <toy> suite", "thesis": "Fig. 26", "quick": True,
           "wall_s": 1.5, "settings": {"iters": 7}, "table": [{"method": "ours", "return": 195.0}],
           "tables": {"ablation": [{"piece": "entropy", "gain": 0.25}]},
           "metrics": {"r2": 0.91}, "notes": ["n1"], "plots": ["toy_curve.png"],
           "environment": {"device_kind": "cpu", "device_count": 1, "git_commit": "abc"}}
    (tmp_path / "toy.json").write_text(json.dumps(rec))
    (tmp_path / "other.json").write_text(json.dumps({"not": "a suite record"}))
    text = write_report(tmp_path).read_text()
    assert "a &lt;toy&gt; suite" in text and "Fig. 26" in text and "iters=7" in text
    assert "<td class='t'>ours</td><td>195</td>" in text and "<h3>ablation</h3>" in text
    assert text.count("data:image/png;base64,") == 1 and "other" not in text
    assert "src=\"http" not in text  # self-contained: nothing fetched
