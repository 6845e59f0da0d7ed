"""common/evaluation/nees.py: the NEES band, a consistent and an overconfident filter, the
integrated autocorrelation time."""

import numpy as np
import pytest
from scipy.stats import chi2

from zenav.common.evaluation.nees import (
    average_band,
    integrated_autocorrelation_time,
    nees_series,
    nees_summary,
)
from zenav.common.geometry import wrap_angle


def test_average_band_is_the_chi2_quantiles_of_the_mean():
    lo, hi = average_band(100)
    assert lo == pytest.approx(chi2.ppf(0.025, 300) / 100) and hi == pytest.approx(chi2.ppf(0.975, 300) / 100)
    assert lo < 3 < hi


def test_nees_of_a_consistent_filter_lies_in_its_band_and_an_overconfident_one_does_not():
    rng = np.random.default_rng(5)
    n = 2000
    cov = np.tile(np.diag([0.01, 0.04, 0.001]), (n, 1, 1))
    err = rng.multivariate_normal(np.zeros(3), cov[0], n)
    gt = np.column_stack((rng.uniform(0, 5, n), rng.uniform(0, 5, n), rng.uniform(-3, 3, n)))
    est = gt + err
    est[:, 2] = wrap_angle(est[:, 2])
    s = nees_summary(gt, est, cov)
    assert s["nees_inside"] and s["nees_mean"] == pytest.approx(3.0, abs=0.3)
    assert s["nees_samples_effective"] == pytest.approx(n, rel=0.3)  # white errors: ~independent
    assert not nees_summary(gt, est, cov / 4)["nees_inside"]
    assert nees_series(gt[:1], est[:1], cov[:1])[0] == pytest.approx(
        float(err[0] @ np.linalg.inv(cov[0]) @ err[0]), rel=1e-9)


def test_a_random_walk_has_a_long_autocorrelation_time():
    rng = np.random.default_rng(6)
    walk = np.cumsum(rng.normal(size=5000))
    assert integrated_autocorrelation_time(walk) > 50
    assert integrated_autocorrelation_time(rng.normal(size=5000)) < 1.5
