"""`python -m benchmarks.compare`: rows matched by suite, metric and table-row label."""

import json

from benchmarks.compare import compare, main


def _write(d, suite, metrics, table):
    d.mkdir(exist_ok=True)
    (d / f"{suite}.json").write_text(json.dumps(
        {"suite": suite, "metrics": metrics, "table": table, "wall_s": 1.0}))


def test_compare_matches_rows_by_label_and_reports_relative_change(tmp_path):
    a, b = tmp_path / "a", tmp_path / "b"
    _write(a, "s", {"acc": 0.5, "note": "x"}, [{"method": "ours", "ret": 100.0},
                                              {"method": "peer", "ret": 50.0}])
    _write(b, "s", {"acc": 0.5, "note": "y"}, [{"method": "peer", "ret": 50.0},
                                              {"method": "ours", "ret": 110.0}])
    rows = {r["metric"]: r for r in compare(a, b)}
    assert rows["acc"]["change"] == "+0.0%"
    assert rows["note"]["change"] == "changed"
    assert rows["table/ours/ret"]["change"] == "+10.0%"       # matched by label, not position
    assert rows["table/peer/ret"]["change"] == "+0.0%"
    hidden = {r["metric"] for r in compare(a, b, rtol=0.05)}
    assert "table/ours/ret" in hidden and "table/peer/ret" not in hidden and "acc" not in hidden
    assert main([str(a), str(tmp_path / "missing")]) == 2


def test_readme_tables_replace_only_the_marked_block(tmp_path):
    import pytest

    from benchmarks._readme import update_readme

    res = tmp_path / "res"
    res.mkdir()
    (res / "glide.json").write_text(json.dumps({
        "suite": "glide", "quick": True, "metrics": {"acc": 0.97},
        "headline": [{"result": "cubes < 10 cm", "jaxabs": 1.0, "baseline": "IS 0.97 | x",
                      "thesis": "73%"}],
        "environment": {"device_kind": "cpu", "cpu_count": 2, "date": "2026-12-18T10:00"}}))
    (res / "toy.json").write_text(json.dumps({
        "suite": "toy", "quick": False, "metrics": {"p": 0.2115, "flag": True, "n": 4}}))
    readme = tmp_path / "README.md"
    readme.write_text("intro\n<!-- results:begin -->\nold\n<!-- results:end -->\nafter\n")
    text = update_readme(readme, res)
    assert text.startswith("intro\n<!-- results:begin -->\n**GLIDE (ch. 3)**")
    assert "| `glide` | cubes < 10 cm | 1 | IS 0.97 \\| x | 73% |" in text
    assert "**Other suites**" in text  # a suite no method lists still shows
    assert "| `toy` | p | 0.2115 |  |  |" in text and "| `toy` | n | 4 |" in text
    assert "flag" not in text and "old" not in text
    assert text.endswith("<!-- results:end -->\nafter\n")
    assert "quick mode on cpu (2 CPUs), 2026-12-18" in text
    readme.write_text("no markers\n")
    with pytest.raises(ValueError, match="needs exactly one"):
        update_readme(readme, res)
