"""experiments.stats: Student t quantiles against t-table values, mean_ci as the t interval, finite_mean_ci
over the finite values."""

import math

import numpy as np
import pytest

from experiments import stats


@pytest.mark.parametrize("probability, df, expected", [
    (0.975, 1, 12.7062), (0.975, 4, 2.7764), (0.975, 9, 2.2622), (0.975, 29, 2.0452), (0.95, 4, 2.1318),
])
def test_t_quantile_matches_the_t_table(probability, df, expected):
    assert stats.t_quantile(probability, df) == pytest.approx(expected, abs=1e-4)


def test_mean_ci_is_the_t_interval():
    summary = stats.mean_ci([1.0, 2.0, 3.0, 4.0, 5.0])
    assert summary["mean"] == 3.0 and summary["n"] == 5
    assert summary["ci"] == pytest.approx(2.7764 * math.sqrt(2.5) / math.sqrt(5), abs=1e-4)
    assert math.isnan(stats.mean_ci([4.0])["ci"])


def test_mean_ci_is_the_student_t_interval():
    values = [0.5, 0.7, 0.6, 0.9, np.nan]
    out = stats.finite_mean_ci(values)
    finite = np.array(values[:4])
    half = 3.182446305284263 * finite.std(ddof=1) / 2.0  # t_{0.975, 3}
    assert out["n"] == 4 and out["nonfinite"] == 1
    assert out["mean"] == pytest.approx(finite.mean()) and out["ci95"] == pytest.approx(half)
    assert stats.finite_mean_ci([np.nan])["mean"] is None
