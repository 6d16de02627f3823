"""Paired bootstrap over test images x seeds: analytic cases."""

from __future__ import annotations

import numpy as np
import pytest

from psvnet.intervals import paired_bootstrap, verdict


def test_a_constant_shift_has_a_point_interval_and_the_verdict_reads_the_margin() -> None:
    b = np.linspace(0.2, 0.9, 12)
    same = paired_bootstrap(b, b)
    assert same["mean"] == same["low"] == same["high"] == 0.0
    shifted = paired_bootstrap(np.stack([b + 0.1, b + 0.1]), b)
    assert shifted["low"] == pytest.approx(0.1) and shifted["high"] == pytest.approx(0.1)
    assert shifted["seeds"] == 2 and shifted["images"] == 12
    assert verdict(shifted, 0.05) == "holds" and verdict(shifted, 0.2) == "does not hold"


def test_seed_to_seed_spread_widens_the_interval() -> None:
    """Two seeds, one +0.2 and one -0.2 on every image: the images alone say nothing varies; resampling the
    seeds must show that a rerun can land anywhere between."""
    n = 20
    a = np.stack([np.full(n, 0.7), np.full(n, 0.3)])
    interval = paired_bootstrap(a, np.full(n, 0.5))
    assert interval["mean"] == pytest.approx(0.0)
    assert interval["low"] <= -0.15 and interval["high"] >= 0.15
    assert verdict(interval) == "not established"


def test_image_spread_sets_the_width_and_the_interval_covers_the_mean() -> None:
    """Holds for any seed of the data (checked on 60): the observed mean inside its interval, within 4 standard
    errors of the true shift, and the width that of a normal mean's (the true shift itself falls outside a
    95 % interval for 1 seed in 20, so it is not asserted)."""
    rng = np.random.default_rng(3)
    b = rng.uniform(0.3, 0.9, 400)
    a = b + 0.05 + rng.normal(0.0, 0.1, 400)
    wide = paired_bootstrap(a[:20], b[:20])
    narrow = paired_bootstrap(a, b)
    assert narrow["low"] < narrow["mean"] < narrow["high"] and abs(narrow["mean"] - 0.05) < 4 * 0.1 / np.sqrt(400)
    assert narrow["high"] - narrow["low"] < wide["high"] - wide["low"]
    assert narrow["high"] - narrow["low"] == pytest.approx(2 * 1.96 * 0.1 / np.sqrt(400), rel=0.2)


def test_tables_that_do_not_pair_are_refused() -> None:
    with pytest.raises(ValueError, match="images"):
        paired_bootstrap(np.zeros(3), np.zeros(4))
    with pytest.raises(ValueError, match="seeds"):
        paired_bootstrap(np.zeros((2, 3)), np.zeros((3, 3)))
    with pytest.raises(ValueError, match="finite"):
        paired_bootstrap(np.array([0.1, np.nan]), np.zeros(2))
