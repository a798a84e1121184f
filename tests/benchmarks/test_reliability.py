"""The reliability suite's cases all pass (each is a bad input or a fault with a known answer)."""

import pytest

from benchmarks.suites import reliability


@pytest.mark.parametrize("case", reliability.foundation_cases(), ids=lambda c: f"{c.area}:{c.name}")
def test_case_passes(case):
    row = reliability.run_case(case)
    assert row["pass"] == "PASS", row


def test_a_case_that_does_not_raise_fails():
    case = reliability.Case("x", "silent", ValueError, "anything", lambda: 42)
    row = reliability.run_case(case)
    assert row["pass"] == "FAIL" and "no error" in row["observed"]
