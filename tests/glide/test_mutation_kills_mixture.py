"""`MixtureConfig`'s bounds at their edges, by exact message (issue 27)."""

import re

import pytest

from jaxabs import glide


@pytest.mark.parametrize("kw,msg", [
    # open at 0: a weight of 0 would make the DP's log-mixture -inf off the items
    (dict(glance_weight=0.0), "`glance_weight` must be in (0, 1), got 0.0."),
    (dict(outlier_weight=0.0), "`outlier_weight` must be in (0, 1), got 0.0."),
    (dict(lookahead=1.0), "`lookahead` must be in [0, 1), got 1.0."),
    (dict(glance_weight=0.5, outlier_weight=0.5),
     "`glance_weight + outlier_weight` must be < 1 (the rest is the item's own weight), got "
     "0.5 + 0.5."),
    (dict(iterations=-1), "`iterations` must be an int >= 0 and <= 1000, got int -1."),
    (dict(iterations=1001), "`iterations` must be an int >= 0 and <= 1000, got int 1001."),
    (dict(num_peaks=0), "`num_peaks` must be an int >= 1 and <= 10000, got int 0."),
    (dict(sigma=-1.0), "`sigma` must be a positive finite number, got -1.0."),
])
def test_mixture_config_refuses_the_edge_values(kw, msg):
    with pytest.raises(ValueError, match="^" + re.escape("MixtureConfig: " + msg) + "$"):
        glide.MixtureConfig(**kw)


def test_mixture_config_accepts_the_closed_edges():
    cfg = glide.MixtureConfig(lookahead=0.0, iterations=0, num_peaks=1, glance_weight=0.5,
                              outlier_weight=0.49)
    assert (cfg.lookahead, cfg.iterations, cfg.num_peaks) == (0.0, 0, 1)
    assert glide.MixtureConfig(iterations=1000, num_peaks=10_000).iterations == 1000
