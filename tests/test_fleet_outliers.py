"""Outliers of a lot (dualdob.fleet.outliers): planted defects found, none else, calibrated false alarms."""

from __future__ import annotations

import numpy as np
import pytest

from dualdob.fleet.outliers import MIN_UNITS, lot_outliers

NOM = np.array([2e-3, 41.5, 0.35, 3.5e-4])
SPREAD = np.array([0.03, 0.02, 0.05, 0.05])     # production scatter (relative)
ERR = np.array([0.002, 0.001, 0.003, 0.003])    # identification error (relative, typical of a fleet sweep)


def make_lot(rng, n, outliers=(), shift=(1.0, 0.7, 3.0, 1.0), err_scale=None):
    """A lot drawn from the statistic's own model: x_i = t_i + e_i, t_i ~ lot, e_i ~ N(0, C_i)."""
    vals, covs = [], []
    for i in range(n):
        e = ERR * np.exp(0.5 * rng.standard_normal(4)) * (1.0 if err_scale is None else err_scale.get(i, 1.0))
        t = NOM * np.exp(SPREAD * rng.standard_normal(4))
        if i in outliers:
            t = t * np.asarray(shift)
        x = t * np.exp(e * rng.standard_normal(4))
        vals.append(dict(zip(("Ka", "wn", "xi", "Ta"), x)))
        covs.append((("Ka", "wn", "xi", "Ta"), np.diag((e * x) ** 2)))
    return [f"u{i:02d}" for i in range(n)], vals, covs


def test_planted_found_and_no_other_even_a_quarter_of_the_lot():
    rng = np.random.default_rng(3)
    for n, out in ((12, (2, 5)), (20, (1, 2, 3, 4, 5)), (40, tuple(range(0, 40, 4)))):
        names, vals, covs = make_lot(rng, n, out)
        r = lot_outliers(names, vals, covs)
        assert r.outliers == [names[i] for i in out], (n, r.outliers)
        # the robust spread estimate is the lot's, not inflated by the outliers
        spread = np.sqrt(np.diag(r.scatter))
        assert np.all(spread < 2.0 * SPREAD) and np.all(spread > 0.3 * SPREAD)


def test_loose_mirror_alone_is_found():
    rng = np.random.default_rng(4)
    names, vals, covs = make_lot(rng, 16, (7,), shift=(0.6, 1.0, 1.0, 1.0))
    assert lot_outliers(names, vals, covs).outliers == ["u07"]


def test_false_alarm_rate_of_a_clean_lot_is_near_alpha():
    # alpha = 1 % per lot; the statistic is approximate for small lots: allow up to 5 % (measured 2.5 % at n = 20)
    rng = np.random.default_rng(5)
    flagged = sum(bool(lot_outliers(*make_lot(rng, 20)).outliers) for _ in range(120))
    assert flagged <= 6


def test_the_unit_covariance_decides():
    # the same offset (wn -8 %, 4 sigma of the lot) is an outlier when the unit was measured well, and not
    # when its own identification is that uncertain (C_i large)
    rng = np.random.default_rng(6)
    names, vals, covs = make_lot(rng, 20)
    vals[4]["wn"] = NOM[1] * 0.85
    assert "u04" in lot_outliers(names, vals, covs).outliers
    c = covs[4][1].copy()
    c[1, 1] = (0.15 * vals[4]["wn"]) ** 2
    covs[4] = (covs[4][0], c)
    assert "u04" not in lot_outliers(names, vals, covs).outliers


def test_lot_without_scatter_tests_each_unit_against_its_error_bars():
    rng = np.random.default_rng(7)
    names, vals, covs = [], [], []
    for i in range(15):
        x = NOM * np.exp(ERR * rng.standard_normal(4))
        if i == 9:
            x = x * np.exp(6 * ERR)     # 6 sigma of its own error in every parameter
        names.append(f"u{i}")
        vals.append(dict(zip(("Ka", "wn", "xi", "Ta"), x)))
        covs.append((("Ka", "wn", "xi", "Ta"), np.diag((ERR * x) ** 2)))
    r = lot_outliers(names, vals, covs)
    assert r.outliers == ["u9"]
    assert np.all(np.sqrt(np.diag(r.scatter)) < 2 * ERR)


@pytest.mark.parametrize("n", [0, 3, MIN_UNITS - 1])
def test_too_few_units_says_so(n):
    rng = np.random.default_rng(8)
    r = lot_outliers(*make_lot(rng, n, (0,) if n else ()))
    assert r.outliers == [] and "not computed" in r.note and not np.isfinite(r.threshold_d2)


def test_fixed_parameter_is_left_out():
    rng = np.random.default_rng(9)
    names, vals, covs = make_lot(rng, 14, (3,))
    covs = [(("Ka", "wn", "xi"), c[:3, :3]) for _, c in covs]   # Ta fixed in every unit
    r = lot_outliers(names, vals, covs)
    assert r.params == ("Ka", "wn", "xi") and r.outliers == ["u03"]
