"""Shared checks for parameters and commands: one set of validators, one wording for every module.

Each takes the value first and the name the message should use second, and raises
ConfigurationError (or the ``error`` given) saying what was expected and what came.
"""

from __future__ import annotations

import math
import numbers

import numpy as np

from drake_baxter.errors import ConfigurationError

__all__ = [
    "port_number",
    "choice",
    "finite_real",
    "finite_vector",
    "is_whole_multiple",
    "nonnegative_finite",
    "parse_list",
    "positive_finite",
    "whole_number",
]


def finite_real(value, name: str, error: type[Exception] = ConfigurationError) -> float:
    """``value`` as a finite float (not a bool, not complex, not a string), else ``error`` naming ``name``."""
    if isinstance(value, bool) or not isinstance(value, (numbers.Real, np.floating, np.integer)):
        raise error(f"{name} must be a real number, got {value!r}")
    try:
        number = float(value)
    except OverflowError:  # an integer past the float range
        raise error(f"{name} must be finite, got an integer of {int(value).bit_length()} bits") from None
    if not math.isfinite(number):
        raise error(f"{name} must be finite, got {value!r}")
    return number


def _bounded(number: float, name: str, value, low: float, strict: bool, maximum: float | None, error) -> float:
    if (number <= low) if strict else (number < low):
        relation = ">" if strict else ">="
        bound = f" and <= {maximum:g}" if maximum is not None else ""
        raise error(f"{name} must be a finite number {relation} {low:g}{bound}, got {value!r}")
    if maximum is not None and number > maximum:
        raise error(f"{name} must be at most {maximum:g}, got {value!r}")
    return number


def positive_finite(
    value, name: str, maximum: float | None = None, error: type[Exception] = ConfigurationError
) -> float:
    """``value`` as a float that is finite, > 0 and at most ``maximum`` (if given)."""
    return _bounded(finite_real(value, name, error), name, value, 0.0, True, maximum, error)


def nonnegative_finite(
    value, name: str, maximum: float | None = None, error: type[Exception] = ConfigurationError
) -> float:
    """``value`` as a float that is finite, >= 0 and at most ``maximum`` (if given)."""
    return _bounded(finite_real(value, name, error), name, value, 0.0, False, maximum, error)


def whole_number(
    value, name: str, minimum: int = 0, maximum: int | None = None, error: type[Exception] = ConfigurationError
) -> int:
    """``value`` as an int in [minimum, maximum] (a bool or a float is refused)."""
    if isinstance(value, bool) or not isinstance(value, (numbers.Integral, np.integer)):
        raise error(f"{name} must be an integer, got {value!r}")
    number = int(value)
    if number < minimum or (maximum is not None and number > maximum):
        upper = f", {maximum}]" if maximum is not None else ", ...)"
        raise error(f"{name} must be an integer in [{minimum}{upper}, got {value!r}")
    return number


def choice(value, choices, name: str, error: type[Exception] = ConfigurationError):
    """``value`` if it is one of ``choices``, else ``error`` listing them."""
    if not isinstance(value, str) or value not in choices:
        raise error(f"{name} must be one of {list(choices)}, got {value!r}")
    return value


def finite_vector(value, name: str, size: int = 3, error: type[Exception] = ConfigurationError) -> np.ndarray:
    """``value`` as a fresh float array of ``size`` finite entries, else ``error`` naming ``name``."""
    if np.iscomplexobj(value):
        raise error(f"{name} must be {size} real numbers, got complex {value!r}")
    try:
        array = np.array(value, dtype=float)  # a copy: callers keep their own arrays writable
    except (TypeError, ValueError) as exc:
        raise error(f"{name} must be {size} numbers, got {value!r}") from exc
    if array.shape != (size,):
        raise error(f"{name} must have shape ({size},), got shape {array.shape}")
    if not np.all(np.isfinite(array)):
        raise error(f"{name} must be finite, got {array.tolist()}")
    return array


def port_number(value: int, flag: str) -> int:
    """``value`` as a TCP port for ``flag``: 0 (any free one) to 65535, else a ConfigurationError."""
    if not 0 <= value <= 65535:
        raise ConfigurationError(f"{flag} {value}: must be in [0, 65535] (0: any free port)")
    return value


def is_whole_multiple(numerator: float, denominator: float) -> bool:
    """Whether numerator / denominator is a whole number >= 1 (to 1e-6 relative): rates and periods
    that must divide one another."""
    ratio = numerator / denominator
    return bool(np.isfinite(ratio)) and abs(ratio - round(ratio)) < 1e-6 * max(1.0, ratio) and round(ratio) >= 1


def parse_list(text, flag: str, convert=str, error: type[Exception] = ConfigurationError) -> list:
    """The items of the comma-separated list ``text`` of the option ``flag``, each through ``convert``
    (``float``, ``str``, ...): the one list parser of every list option. Refuses, naming ``flag``, an
    empty list (``""``, ``","``), an empty item (``"1,,2"``), an item ``convert`` refuses, and a
    duplicate (``"100,100"``: one cell run twice would count twice in every statistic)."""
    text = "" if text is None else str(text)
    items = [item.strip() for item in text.split(",")]
    if not any(items):
        raise error(f"{flag} {text!r}: an empty list; give one or more comma-separated values")
    if not all(items):
        raise error(f"{flag} {text!r}: an empty item between commas")
    values = []
    for item in items:
        try:
            value = convert(item)
        except (ValueError, TypeError) as cause:
            raise error(f"{flag} {text!r}: {item!r} is not valid ({cause})") from None
        if isinstance(value, float) and not math.isfinite(value):
            raise error(f"{flag} {text!r}: {item!r} is not finite")
        values.append(value)
    repeated = sorted({str(v) for i, v in enumerate(values) if v in values[:i]})
    if repeated:
        raise error(f"{flag} {text!r}: {', '.join(repeated)} given more than once")
    return values
