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
