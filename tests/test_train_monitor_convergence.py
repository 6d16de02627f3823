"""The noise-aware convergence rule (psvnet.train_monitor.convergence) on curves that rise, plateau and swing."""

from __future__ import annotations

import numpy as np

from psvnet.train_monitor import RISING_TOLERANCE, convergence

STEPS = list(range(25, 225, 25))  # the demo's 8 validation points


def _curve(values) -> list[tuple[int, float]]:
    return list(zip(STEPS, (float(v) for v in values), strict=True))


def test_a_steadily_rising_curve_is_unconverged() -> None:
    converged, why = convergence(_curve(np.linspace(0.5, 0.8, 8)))
    assert converged is False and "still rising" in why


def test_a_plateau_is_converged() -> None:
    converged, _ = convergence(_curve([0.5, 0.7, 0.78, 0.8, 0.8, 0.8, 0.8, 0.8]))
    assert converged is True


def test_a_swing_around_a_plateau_is_converged_though_its_last_two_points_rise() -> None:
    swing = [0.6, 0.7, 0.8, 0.84, 0.80, 0.72, 0.84, 0.84]  # last point +0.12 over the three-quarter point
    converged, why = convergence(_curve(swing))
    assert converged is True and "standard error" in why


def test_a_noisy_but_clearly_rising_curve_is_unconverged() -> None:
    rng = np.random.default_rng(0)
    rising = np.linspace(0.4, 0.9, 8) + rng.normal(0, 0.01, 8)
    assert convergence(_curve(rising))[0] is False


def test_the_tolerance_separates_a_small_from_a_large_rise() -> None:
    small = np.linspace(0.8, 0.8 + RISING_TOLERANCE / 2, 8)
    assert convergence(_curve(small))[0] is True


def test_too_few_points() -> None:
    assert convergence([])[0] is None and convergence([(10, 0.5)])[0] is None
    assert convergence([(10, 0.5), (20, 0.6)])[0] is False and convergence([(10, 0.5), (20, 0.51)])[0] is True
