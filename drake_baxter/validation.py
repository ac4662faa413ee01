"""Shared checks for parameters and commands: one wording for every module's errors."""

from __future__ import annotations

import numpy as np

from drake_baxter.errors import ConfigurationError

__all__ = ["finite_vector", "is_whole_multiple", "positive_finite"]


def finite_vector(value, name: str, size: int = 3, error: type[Exception] = ConfigurationError) -> np.ndarray:
    """``value`` as a fresh float array of ``size`` finite entries, else ``error`` naming ``name``."""
    try:
        array = np.array(value, dtype=float)  # a copy: callers keep their own arrays writable
    except (TypeError, ValueError) as exc:
        raise error(f"{name} must be {size} numbers, got {value!r}") from exc
    if array.shape != (size,):
        raise error(f"{name} must have shape ({size},), got shape {array.shape}")
    if not np.all(np.isfinite(array)):
        raise error(f"{name} must be finite, got {array.tolist()}")
    return array


def is_whole_multiple(numerator: float, denominator: float) -> bool:
    """Whether numerator / denominator is a whole number >= 1 (to 1e-6 relative): rates and periods
    that must divide one another."""
    ratio = numerator / denominator
    return bool(np.isfinite(ratio)) and abs(ratio - round(ratio)) < 1e-6 * max(1.0, ratio) and round(ratio) >= 1


def positive_finite(value, name: str) -> float:
    """``value`` as a float that is finite and > 0, else ConfigurationError naming ``name``."""
    try:
        number = float(value)
    except (TypeError, ValueError) as exc:
        raise ConfigurationError(f"{name} must be a number, got {value!r}") from exc
    if not (np.isfinite(number) and number > 0.0):
        raise ConfigurationError(f"{name} must be finite and > 0, got {value!r}")
    return number
