"""Answers as statistics: a paired verdict per frame (a z-score from the references' standard
errors) and, across frames, the median ratio with a bootstrap 95% interval and a Wilcoxon
signed-rank test (SciPy). An interval that holds 1 is "undecided"."""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

Z = 1.96                  # two-sided 95%
CONFIDENCE = 0.95
RESAMPLES = 9999
SEED = 0                  # the bootstrap's: answers reproduce from the rows
UNDECIDED = "undecided"


def paired_verdict(a: float, se_a: float, b: float, se_b: float, names=("A", "B")) -> str:
    """Which of two errors measured on one reference is lower: names[0], names[1] or
    'undecided' (|a - b| < Z x (se_a + se_b): the sum bounds the difference's standard error,
    `metrics.relmse_se`). '-' where a value is missing."""
    if not (a == a and b == b):
        return "-"
    se = (se_a if se_a == se_a else 0.0) + (se_b if se_b == se_b else 0.0)
    if abs(a - b) <= Z * se:
        return UNDECIDED
    return names[0] if a < b else names[1]


@dataclass(frozen=True)
class Across:
    """The median of per-frame ratios (A / B) with its bootstrap interval over frames, the
    Wilcoxon signed-rank p of the paired differences, and the answer: names[0] where the
    interval lies below 1 and p < 1 - CONFIDENCE, names[1] where it lies above, else 'undecided'
    (fewer than 3 frames are always undecided)."""
    n: int
    median: float
    low: float
    high: float
    p: float
    answer: str

    def interval(self) -> str:
        if self.n < 2 or not self.low == self.low:
            return f"{self.median:.2f}" if self.n else "-"
        return f"{self.median:.2f} [{self.low:.2f}, {self.high:.2f}]"

    def p_text(self) -> str:
        return "-" if not self.p == self.p else (f"{self.p:.2g}" if self.p >= 1e-4 else "<1e-4")


def across(a, b, names=("A", "B")) -> Across:
    """`Across` of paired per-frame errors a, b (lower is better): ratios a / b where b > 0."""
    from scipy import stats
    a, b = np.asarray(a, float), np.asarray(b, float)
    keep = np.isfinite(a) & np.isfinite(b) & (b > 0)
    a, b = a[keep], b[keep]
    n, med, lo, hi = median_interval(a / b)
    if n == 0:
        return Across(0, float("nan"), float("nan"), float("nan"), float("nan"), UNDECIDED)
    d = a - b
    p = float(stats.wilcoxon(d).pvalue) if n >= 2 and np.any(d != 0) else float("nan")
    sure = lo == lo and p == p and p < 1 - CONFIDENCE
    if sure and hi < 1:
        ans = names[0]
    elif sure and lo > 1:
        ans = names[1]
    else:
        ans = UNDECIDED
    return Across(n, med, lo, hi, p, ans)


def median_interval(x) -> tuple[int, float, float, float]:
    """(n, median, low, high) of the finite values of x: the median with its bootstrap 95%
    interval (NaN bounds below 3 values)."""
    from scipy import stats
    x = np.asarray(x, float)
    x = x[np.isfinite(x)]
    n = len(x)
    if n == 0:
        return 0, float("nan"), float("nan"), float("nan")
    med = float(np.median(x))
    if n < 3 or np.ptp(x) == 0:
        return n, med, (float("nan") if n < 3 else med), (float("nan") if n < 3 else med)
    ci = stats.bootstrap((x,), np.median, confidence_level=CONFIDENCE, n_resamples=RESAMPLES,
                         method="percentile", random_state=np.random.default_rng(SEED)).confidence_interval
    return n, med, float(ci.low), float(ci.high)
