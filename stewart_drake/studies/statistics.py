"""The statistics of a study's report, on scipy (the method: docs/statistics.md).

- :func:`proportion_interval`: the Wilson score interval of a fraction of samples
  (``scipy.stats.binomtest(k, n).proportion_ci(method="wilson")``);
- :func:`rank_correlation`: Spearman's rho and its two-sided p (``scipy.stats.spearmanr``);
- :func:`holm`: Holm's step-down adjustment of a family of p-values (uniformly more
  powerful than Bonferroni's, with the same family-wise error guarantee);
- :func:`paired_difference`: by how much one controller leads another on the same plants:
  the median of the paired differences, a seeded paired bootstrap interval of it
  (``scipy.stats.bootstrap``) and the Wilcoxon signed-rank p (``scipy.stats.wilcoxon``);
- :func:`median_interval`, :func:`mean_interval`: a median with its distribution-free
  (sign-test) interval, a mean with Student's t interval (the calibration study's paired
  improvement).

A run that did not complete has an infinite error (it lost the task): it ranks last, and in
a paired difference it counts as an infinitely large one (a pair where both failed says
nothing about the lead and is left out).
"""

from __future__ import annotations

import math
import warnings

import numpy as np
from scipy import stats

CONFIDENCE = 0.95
BOOTSTRAP_RESAMPLES = 9999
BOOTSTRAP_SEED = 0  # the interval is the same on every rerun of the report


def proportion_interval(successes: int, trials: int) -> tuple[float, float]:
    """The Wilson score interval (95 %) of ``successes`` in ``trials``; (0, 1) for none."""
    from scipy.stats import binomtest

    if trials == 0:
        return 0.0, 1.0
    ci = binomtest(int(successes), int(trials)).proportion_ci(CONFIDENCE, method="wilson")
    return float(ci.low), float(ci.high)


def rank_correlation(x, y) -> tuple[float, float]:
    """Spearman's ``(rho, p)`` of ``x`` and ``y`` over the pairs where both are numbers
    (an infinity ranks at its end); ``(nan, nan)`` when fewer than three pairs remain or
    either side is constant."""
    from scipy.stats import spearmanr

    x, y = np.asarray(x, dtype=float), np.asarray(y, dtype=float)
    keep = ~(np.isnan(x) | np.isnan(y))
    x, y = x[keep], y[keep]
    if len(x) < 3 or len(np.unique(x)) < 2 or len(np.unique(y)) < 2:
        return math.nan, math.nan
    result = spearmanr(x, y)
    return float(result.statistic), float(result.pvalue)


def holm(p_values, family_size: int | None = None) -> np.ndarray:
    """Holm-adjusted p-values, in the order given: the i-th smallest p (from 1) becomes
    ``max over j <= i of min(1, (m - j + 1) p_(j))``. ``family_size`` m defaults to the
    number of p-values; give it when ``p_values`` are only the smallest of a larger family
    (their adjusted values depend on nothing else)."""
    p = np.asarray(p_values, dtype=float)
    m = len(p) if family_size is None else int(family_size)
    if len(p) > m:
        raise ValueError(f"family_size = {m} is smaller than the {len(p)} p-values given")
    order = np.argsort(p, kind="stable")
    factors = m - np.arange(len(p))
    adjusted = np.minimum(1.0, np.maximum.accumulate(factors * p[order]))
    out = np.empty_like(adjusted)
    out[order] = adjusted
    return out


def paired_difference(first, second) -> dict:
    """How much ``first`` leads ``second`` on the same samples: the median of
    ``second - first`` (positive: ``first`` has the smaller error), its paired percentile
    bootstrap 95 % interval (seeded) and the two-sided Wilcoxon signed-rank p of the
    differences (zero differences left out, as Wilcoxon's test does)."""
    from scipy.stats import bootstrap, wilcoxon

    first, second = np.asarray(first, dtype=float), np.asarray(second, dtype=float)
    with np.errstate(invalid="ignore"):
        difference = second - first
    keep = ~np.isnan(difference)  # both failed (inf - inf): no information on the lead
    first, second, difference = first[keep], second[keep], difference[keep]
    out = {"samples": int(len(difference)), "median": math.nan, "ci95": [math.nan, math.nan]}
    out["wilcoxon_p"] = math.nan
    if len(difference) == 0:
        return out
    out["median"] = float(np.median(difference))
    if len(difference) >= 2:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # degenerate resamples (all equal) are fine
            ci = bootstrap(
                (first, second),
                lambda a, b, axis: np.median(b - a, axis=axis),
                paired=True,
                vectorized=True,
                confidence_level=CONFIDENCE,
                n_resamples=BOOTSTRAP_RESAMPLES,
                method="percentile",
                rng=np.random.default_rng(BOOTSTRAP_SEED),
            ).confidence_interval
        out["ci95"] = [float(ci.low), float(ci.high)]
    nonzero = difference[difference != 0]
    out["wilcoxon_p"] = float(wilcoxon(nonzero).pvalue) if len(nonzero) else 1.0
    return out


def median_interval(values: np.ndarray, confidence: float = CONFIDENCE) -> dict:
    """The median of ``values`` and a distribution-free interval for it: the order
    statistics ``[x_(j), x_(n+1-j)]`` with the largest ``j`` whose coverage ``1 - 2
    P(Binomial(n, 1/2) <= j - 1)`` is at least ``confidence``."""
    x = np.sort(np.asarray(values, dtype=float))
    n = len(x)
    if n == 0:
        return {"median": math.nan, "ci95": [math.nan, math.nan], "coverage": math.nan}
    j = 0
    while j + 1 <= n // 2 and stats.binom.cdf(j, n, 0.5) <= (1 - confidence) / 2:
        j += 1
    if j == 0:
        return {"median": float(np.median(x)), "ci95": [-math.inf, math.inf], "coverage": 1.0}
    return {
        "median": float(np.median(x)),
        "ci95": [float(x[j - 1]), float(x[n - j])],
        "coverage": float(1 - 2 * stats.binom.cdf(j - 1, n, 0.5)),
    }


def mean_interval(values: np.ndarray) -> dict:
    """The mean with a Student t 95 % interval (NaN when a value is infinite)."""
    x = np.asarray(values, dtype=float)
    if len(x) < 2 or not np.all(np.isfinite(x)):
        return {"mean": math.nan, "ci95": [math.nan, math.nan]}
    half = stats.t.ppf(0.975, len(x) - 1) * np.std(x, ddof=1) / math.sqrt(len(x))
    mean = float(np.mean(x))
    return {"mean": mean, "ci95": [mean - half, mean + half]}
