"""Mean and Student-t confidence interval over seeds, with NumPy only (no SciPy dependency).

`mean_ci` is the statistic (per column of an array, NaN where undefined); `finite_mean_ci` the same over the
finite values of a list, as JSON numbers (the claims experiment's metrics)."""

from __future__ import annotations

import math

import numpy as np


def _t_cdf(t: float, df: int) -> float:
    """Student t CDF for t >= 0 (Simpson's rule on the density; smooth, so 4,000 panels are plenty)."""
    log_norm = math.lgamma((df + 1) / 2) - math.lgamma(df / 2) - 0.5 * math.log(df * math.pi)
    x = np.linspace(0.0, t, 4001)
    pdf = np.exp(log_norm - (df + 1) / 2 * np.log1p(x * x / df))
    weights = np.ones_like(x)
    weights[1:-1:2], weights[2:-1:2] = 4.0, 2.0
    return 0.5 + float(np.sum(weights * pdf)) * (x[1] - x[0]) / 3


def t_quantile(probability: float, df: int) -> float:
    """The `probability` quantile (> 0.5) of Student's t with `df` degrees of freedom (bisection)."""
    if not 0.5 < probability < 1 or df < 1:
        raise ValueError(f"t_quantile: need 0.5 < probability < 1 and df >= 1, got {probability}, {df}")
    low, high = 0.0, 1.0
    while _t_cdf(high, df) < probability:
        high *= 2
    for _ in range(60):
        mid = (low + high) / 2
        low, high = (mid, high) if _t_cdf(mid, df) < probability else (low, mid)
    return (low + high) / 2


def mean_ci(values, level: float = 0.95) -> dict:
    """{"mean", "ci" (half width of the two-sided t interval; NaN for one value), "n", "std"} of `values`
    (the axis 0 of an array: per column)."""
    values = np.asarray(values, np.float64)
    n = values.shape[0]
    mean = values.mean(axis=0)
    std = values.std(axis=0, ddof=1) if n > 1 else np.full_like(mean, np.nan)
    half = t_quantile(0.5 + level / 2, n - 1) * std / math.sqrt(n) if n > 1 else np.full_like(mean, np.nan)
    return {"mean": mean, "ci": half, "n": n, "std": std}


def finite_mean_ci(values) -> dict:
    """`mean_ci` of the finite values as plain JSON numbers: {"mean", "ci95" (the half width of the 95 % t
    interval; None for fewer than two values), "std" (0 for one value), "n" (finite values), "nonfinite"
    (the others, left out)}; mean and std None when no value is finite."""
    values = np.asarray(values, np.float64)
    finite = values[np.isfinite(values)]
    n = finite.size
    out = {"n": int(n), "nonfinite": int(values.size - n)}
    if n == 0:
        return {**out, "mean": None, "ci95": None, "std": None}
    s = mean_ci(finite)
    return {**out, "mean": float(s["mean"]), "ci95": float(s["ci"]) if n > 1 else None,
            "std": float(s["std"]) if n > 1 else 0.0}
