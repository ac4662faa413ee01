"""The thesis's statistics (chapter 6: t-tests and one-way ANOVA) on samples of runs, in plain numpy.

Both tests need the regularized incomplete beta function I_x(a, b): the Student t and F tails are
expressions in it. It is evaluated by its continued fraction (Lentz's method, as in Numerical
Recipes section 6.4), which converges fast for x < (a + 1) / (a + b + 2), and by the symmetry
I_x(a, b) = 1 - I_{1-x}(b, a) otherwise.
"""

from __future__ import annotations

import math

import numpy as np

from drake_baxter.errors import ConfigurationError

__all__ = [
    "f_sf",
    "mean_and_standard_error",
    "one_way_anova",
    "regularized_beta",
    "student_t_sf",
    "student_t_test",
    "welch_t_test",
]

_EPS, _TINY, _MAX_TERMS = 1e-15, 1e-300, 500


def _beta_fraction(x: float, a: float, b: float) -> float:
    """The continued fraction of I_x(a, b) (Numerical Recipes' betacf), modified Lentz."""
    c, d = 1.0, 1.0 - (a + b) * x / (a + 1.0)
    d = 1.0 / (d if abs(d) > _TINY else _TINY)
    h = d
    for m in range(1, _MAX_TERMS):
        for numerator in (
            m * (b - m) * x / ((a + 2 * m - 1) * (a + 2 * m)),
            -(a + m) * (a + b + m) * x / ((a + 2 * m) * (a + 2 * m + 1)),
        ):
            d = 1.0 + numerator * d
            d = 1.0 / (d if abs(d) > _TINY else _TINY)
            c = 1.0 + numerator / c
            c = c if abs(c) > _TINY else _TINY
            h *= d * c
        if abs(d * c - 1.0) < _EPS:
            return h
    raise ArithmeticError(f"the incomplete beta fraction did not converge (x={x}, a={a}, b={b})")


def regularized_beta(x: float, a: float, b: float) -> float:
    """I_x(a, b) for 0 <= x <= 1 and a, b > 0."""
    if not (a > 0 and b > 0 and 0.0 <= x <= 1.0):
        raise ConfigurationError(f"regularized_beta needs 0 <= x <= 1 and a, b > 0, got x={x}, a={a}, b={b}")
    if x in (0.0, 1.0):
        return x
    log_front = math.lgamma(a + b) - math.lgamma(a) - math.lgamma(b) + a * math.log(x) + b * math.log1p(-x)
    if x < (a + 1.0) / (a + b + 2.0):
        return math.exp(log_front) * _beta_fraction(x, a, b) / a
    return 1.0 - math.exp(log_front) * _beta_fraction(1.0 - x, b, a) / b


def student_t_sf(t: float, df: float) -> float:
    """P(T > t) for Student's t with ``df`` degrees of freedom."""
    tail = 0.5 * regularized_beta(df / (df + t * t), df / 2.0, 0.5)
    return tail if t >= 0 else 1.0 - tail


def f_sf(f: float, d1: float, d2: float) -> float:
    """P(F > f) for the F distribution with (d1, d2) degrees of freedom."""
    if f <= 0:
        return 1.0
    return regularized_beta(d2 / (d2 + d1 * f), d2 / 2.0, d1 / 2.0)


def _sample(values, name: str) -> np.ndarray:
    x = np.asarray(values, dtype=float).reshape(-1)
    if x.size < 2 or not np.all(np.isfinite(x)):
        raise ConfigurationError(f"{name}: a test needs at least two finite values, got {x.size}")
    return x


def welch_t_test(a, b) -> dict:
    """Welch's two-sided t-test of equal means (unequal variances): t, df (Welch-Satterthwaite), p.
    Two samples without any spread have p = 1 if their means are equal, else 0."""
    a, b = _sample(a, "welch_t_test a"), _sample(b, "welch_t_test b")
    va, vb = a.var(ddof=1) / a.size, b.var(ddof=1) / b.size
    diff = float(a.mean() - b.mean())
    if va + vb == 0.0:
        return {
            "t": math.copysign(math.inf, diff) if diff else 0.0,
            "df": float(a.size + b.size - 2),
            "p": 1.0 if diff == 0 else 0.0,
        }
    t = diff / math.sqrt(va + vb)
    df = (va + vb) ** 2 / (va**2 / (a.size - 1) + vb**2 / (b.size - 1))
    return {"t": t, "df": df, "p": min(1.0, 2.0 * student_t_sf(abs(t), df))}


def one_way_anova(*groups) -> dict:
    """One-way ANOVA of equal means across ``groups``: F, (df_between, df_within), p."""
    samples = [_sample(g, f"one_way_anova group {i}") for i, g in enumerate(groups)]
    if len(samples) < 2:
        raise ConfigurationError("one_way_anova needs at least two groups")
    every = np.concatenate(samples)
    between = sum(s.size * (s.mean() - every.mean()) ** 2 for s in samples)
    within = sum(((s - s.mean()) ** 2).sum() for s in samples)
    d1, d2 = len(samples) - 1, every.size - len(samples)
    if within == 0.0:
        return {"F": math.inf if between else 0.0, "df": [d1, d2], "p": 0.0 if between else 1.0}
    f = (between / d1) / (within / d2)
    return {"F": float(f), "df": [d1, d2], "p": f_sf(f, d1, d2)}


def student_t_test(a, b) -> dict:
    """Student's two-sided two-sample t-test of equal means (pooled variance): t, df = n_a + n_b - 2, p.
    Two samples without any spread have p = 1 if their means are equal, else 0."""
    a, b = _sample(a, "student_t_test a"), _sample(b, "student_t_test b")
    df = a.size + b.size - 2
    pooled = (((a - a.mean()) ** 2).sum() + ((b - b.mean()) ** 2).sum()) / df
    diff = float(a.mean() - b.mean())
    if pooled == 0.0:
        return {"t": math.copysign(math.inf, diff) if diff else 0.0, "df": float(df), "p": 1.0 if diff == 0 else 0.0}
    t = diff / math.sqrt(pooled * (1.0 / a.size + 1.0 / b.size))
    return {"t": t, "df": float(df), "p": min(1.0, 2.0 * student_t_sf(abs(t), df))}


def mean_and_standard_error(values) -> dict:
    """{"mean", "se", "n"} of the finite values: the standard error of the mean is s / sqrt(n) with the
    sample standard deviation s (ddof 1), as the thesis's error bars (6.3); None where n is too small."""
    x = np.asarray([v for v in values if v is not None and math.isfinite(v)], dtype=float)
    return {
        "mean": float(x.mean()) if x.size else None,
        "se": float(x.std(ddof=1) / math.sqrt(x.size)) if x.size > 1 else None,
        "n": int(x.size),
    }
