"""perceptor-zoo's quick/full settings and the README's ablation headline (issues 23, 26)."""

import pytest

from benchmarks import _readme
from benchmarks._registry import suites
from benchmarks._settings import resolve


def test_quick_zoo_runs_four_tasks_and_full_all_eight():
    from benchmarks.suites import perceptor_zoo as zoo

    declared = suites()["perceptor-zoo"].settings
    quick = resolve("perceptor-zoo", declared, quick=True)
    full = resolve("perceptor-zoo", declared, quick=False)
    assert quick["tasks"] == "dot,bandit,eight,reach" and full["tasks"] == ""
    assert (quick["timing"], full["timing"], quick["evals"], full["evals"]) == (False, True, 4, 10)
    names = [t.name for t in zoo.make_tasks(tuple(quick["tasks"].split(",")))]
    assert names == ["dot 8x24 (issue)", "contextual bandit", "8 symbols, continuous action",
                     "reach (sparse, continuous)"]
    assert len(zoo.make_tasks(None)) == 8


def test_ablation_headline_lists_the_one_piece_out_rules_only():
    m = {"default_success_fraction": 0.75, "- std floor_success_fraction": 0.5,
         "thesis (eq. 39-41)_success_fraction": 0.25, "+ GAE(0.95)_success_fraction": 1.0}
    text = _readme._ablation(m)
    assert text == "- std floor 50%; + GAE(0.95) 100%"
    with pytest.raises(KeyError):
        _readme._ablation({"default_success_fraction": 1.0})
