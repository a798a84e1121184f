"""The one-line mutation runner (`benchmarks.mutation`): mutants, scratch copy, resume."""

import ast
import json
import textwrap

from benchmarks import mutation as M

_MODULE = textwrap.dedent('''\
    """Doc: 1 < 2 is not mutated."""

    def f(x: int = 3) -> int:
        if not x > 0 and x == 1:
            return -x
        return x + 2 * x
    ''')


def _repo(tmp_path, test_body="from jaxabs.mod import f\n\ndef test_f():\n    assert f(1) == 3\n"):
    (tmp_path / "jaxabs").mkdir(parents=True)
    (tmp_path / "jaxabs" / "mod.py").write_text(_MODULE)
    (tmp_path / "jaxabs" / "__init__.py").write_text("")
    (tmp_path / "tests").mkdir()
    (tmp_path / "tests" / "test_mod.py").write_text(test_body)
    (tmp_path / "benchmarks").mkdir()
    return tmp_path


def test_mutants_are_one_line_parse_and_cover_the_operator_kinds(tmp_path):
    root = _repo(tmp_path)
    ms = M.mutants("jaxabs/mod.py", root)
    orig = _MODULE.splitlines()
    got = {}
    for m in ms:
        new = m.source.splitlines()
        assert len(new) == len(orig)
        diff = [i for i, (a, b) in enumerate(zip(orig, new, strict=True)) if a != b]
        assert diff == [m.line - 1]                       # exactly the stated line changed
        assert new[m.line - 1].strip() == m.mutated and orig[m.line - 1].strip() == m.original
        ast.parse(m.source)
        got.setdefault(m.kind, set()).add(m.mutated)
    assert got["compare"] == {"if not (x >= 0) and x == 1:", "if not x > 0 and (x != 1):"}
    assert got["bool"] == {"if (not x > 0 or x == 1):"}
    assert got["not"] == {"if x > 0 and x == 1:"}
    assert got["neg"] == {"return x"}
    assert got["arith"] == {"return (x - 2 * x)", "return x + (2 / x)"}
    assert got["return"] == {"return None"}
    assert got["const"] == {"def f(x: int = 4) -> int:", "if not x > 1 and x == 1:",
                            "if not x > 0 and x == 2:", "return x + 3 * x"}
    assert all(m.line > 1 for m in ms)                    # the docstring is left alone
    # the seeded sample is stable and a subset
    a, b = (M.sample(ms, 3, 7, "jaxabs/mod.py") for _ in range(2))
    assert a == b and len(a) == 3 and set(a) <= set(ms)


def test_runs_in_a_scratch_copy_and_resume_skips_done_mutants(tmp_path, monkeypatch):
    monkeypatch.setenv("PYTEST_DISABLE_PLUGIN_AUTOLOAD", "1")   # bare pytest: fast start
    root = _repo(tmp_path / "repo")
    results = tmp_path / "out.json"
    tests_map = {"jaxabs/mod.py": ["tests/test_mod.py"]}
    logs = []
    M.run(["jaxabs/mod.py"], per_module=2, seed=0, results_path=results, timeout=60, root=root,
          tests_map=tests_map, log=logs.append)
    assert (root / "jaxabs" / "mod.py").read_text() == _MODULE   # working tree untouched
    recs = json.loads(results.read_text())
    assert len(recs) == 2
    key_prefix = f"jaxabs/mod.py@{M.content_hash(_MODULE)}|"
    assert all(k.startswith(key_prefix) for k in recs)
    # seed 0 samples these two; the test (f(1) == 3) runs the mutated copy: one is killed
    status = {(r["line"], r["mutated"]): r["status"] for r in recs.values()}
    assert status == {(3, "def f(x: int = 4) -> int:"): "survived",
                      (6, "return None"): "killed"}
    # a rerun with the same sample runs nothing (no test process: nothing logged)
    logs.clear()
    M.run(["jaxabs/mod.py"], per_module=2, seed=0, results_path=results, timeout=60, root=root,
          tests_map=tests_map, log=logs.append)
    assert logs == [] and json.loads(results.read_text()) == recs
    # the summary scores the current content; a survivor listed as equivalent is excluded
    summ = M.summarise(recs, ["jaxabs/mod.py"], root, eqs=[])
    s = summ["jaxabs/mod.py"]
    assert s["mutants"] == 2 and s["killed"] + len(s["survivors"]) == 2
    eqs = [{"file": r["file"], "original": r["original"], "mutated": r["mutated"], "reason": "x"}
           for r in s["survivors"]]
    s2 = M.summarise(recs, ["jaxabs/mod.py"], root, eqs=eqs)["jaxabs/mod.py"]
    assert s2["survivors"] == [] and s2["score"] == 1.0
    # an edited module is a different key: nothing of it counts as done
    (root / "jaxabs" / "mod.py").write_text(_MODULE + "\n")
    assert M.summarise(recs, ["jaxabs/mod.py"], root, eqs=[]) == {}


def test_retry_survivors_follows_an_edited_module(tmp_path, monkeypatch):
    monkeypatch.setenv("PYTEST_DISABLE_PLUGIN_AUTOLOAD", "1")
    root = _repo(tmp_path / "repo")
    results = tmp_path / "out.json"
    kw = dict(seed=0, results_path=results, timeout=60, root=root,
              tests_map={"jaxabs/mod.py": ["tests/test_mod.py"]}, log=lambda *_: None)
    M.run(["jaxabs/mod.py"], per_module=2, **kw)
    # The survivor (the default 3 -> 4) is found again after an edit shifted its line, and
    # is run on the new content; nothing else is (a sample of 0).
    edited = _MODULE.replace('"""Doc: 1 < 2 is not mutated."""\n',
                             '"""Doc: 1 < 2 is not mutated."""\n\nimport math  # noqa\n')
    (root / "jaxabs" / "mod.py").write_text(edited)
    recs = M.run(["jaxabs/mod.py"], per_module=0, retry_survivors=True, **kw)
    new = {k: r for k, r in recs.items() if k.startswith(f"jaxabs/mod.py@{M.content_hash(edited)}")}
    assert [(r["line"], r["mutated"], r["status"]) for r in new.values()] == [
        (5, "def f(x: int = 4) -> int:", "survived")]
    # The old version's record stays (summaries count the current content only), and a
    # survivor is rerun, not dropped, by the next retry (an interrupted retry loses nothing).
    assert sum(r["status"] == "survived" for r in recs.values()) == 2
    assert M.summarise(recs, ["jaxabs/mod.py"], root, eqs=[])["jaxabs/mod.py"]["mutants"] == 1
    logs = []
    M.run(["jaxabs/mod.py"], per_module=0, retry_survivors=True, **{**kw, "log": logs.append})
    assert any("def f(x: int = 4)" in line for line in logs)
