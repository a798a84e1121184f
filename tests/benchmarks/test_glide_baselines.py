"""The GLIDE suite's classical baseline segmenters (I-DT fixations, dwell grouping)."""

import numpy as np
import pytest

from benchmarks.suites._glide_baselines import dwell_segmentation, idt_fixations


def test_idt_and_dwell_segmentation():
    rng = np.random.default_rng(0)
    a = rng.normal(0, 0.002, (20, 2))
    jump = np.array([[0.3, 0.0], [0.6, 0.0]])
    b = np.array([1.0, 0.0]) + rng.normal(0, 0.002, (30, 2))
    pts = np.concatenate([a, jump, b])
    # brute-force I-DT definition: maximal windows of dispersion <= 0.02 and >= 5 samples
    assert idt_fixations(pts, max_dispersion=0.02, min_samples=5) == [(0, 20), (22, 52)]
    cuts = dwell_segmentation(pts, 2, max_dispersion=0.02, min_samples=5)
    np.testing.assert_array_equal(cuts, [0, 20, 22, 52])
    with pytest.raises(ValueError, match="points"):
        idt_fixations(np.zeros((3, 3)), max_dispersion=1.0, min_samples=2)
