"""`localise` by hand: per-symbol and per-group means, and its argument errors (issue 27)."""

import re

import numpy as np
import pytest

from jaxabs import glide

PLAN = (("pick", "a", "L1"), ("place", "a", "P1"), ("pick", "b", "L2"), ("place", "b", "P2"))
# 7 segments of 2 fixations: actions at [0, 2), [4, 6), [8, 10), [12, 14)
CUTS = [0, 2, 4, 6, 8, 10, 12, 14]
FIX = np.array([[0.0, 0.0], [0.0, 0.2],      # pick a at L1
                [9.0, 9.0], [9.0, 9.0],      # transition (not localised)
                [1.0, 0.0], [1.0, 0.2],      # place a at P1
                [9.0, 9.0], [9.0, 9.0],
                [0.5, 0.5], [0.5, 0.7],      # pick b at L2
                [9.0, 9.0], [9.0, 9.0],
                [3.0, 0.0], [3.0, 0.2]])     # place b at P2


def test_localise_means_per_symbol_and_per_group():
    seg = glide.Segmentation.from_cuts([PLAN], CUTS)
    out = glide.localise(FIX, seg, group=lambda s: "P" if s.startswith("P") else s)
    assert sorted(out) == ["L1", "L2", "P", "P1", "P2"]
    want = {"L1": [0.0, 0.1], "L2": [0.5, 0.6], "P1": [1.0, 0.1], "P2": [3.0, 0.1],
            "P": [2.0, 0.1]}                 # the group: both place dwells together
    for s, m in want.items():
        np.testing.assert_allclose(out[s][0], m, atol=1e-6, err_msg=s)
    # a group equal to its one symbol keeps the symbol's fit; P pools x in {1, 3}: var 1
    assert out["P"][1][0, 0] == pytest.approx(1.0, abs=1e-6)
    np.testing.assert_allclose(glide.localise(FIX, seg)["L1"][0], want["L1"], atol=1e-6)
    assert "P" not in glide.localise(FIX, seg)


def test_localise_argument_errors_by_message():
    seg = glide.Segmentation.from_cuts([PLAN], CUTS)
    with pytest.raises(ValueError, match=re.escape("localise: `fixations` must")):
        glide.localise(FIX[:, :1], seg)
    with pytest.raises(TypeError, match=re.escape(
            "localise: `group` must be callable or None, got str.")):
        glide.localise(FIX, seg, group="P")
    with pytest.raises(TypeError, match=re.escape("localise: `robust` must be a bool, got int.")):
        glide.localise(FIX, seg, robust=1)
