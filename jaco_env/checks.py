"""Argument checks with errors that name the argument and the value (the package's
rule: bad input is refused before it reaches the simulation)."""

from __future__ import annotations

import math
import numbers


def positive_numbers(**values) -> None:
    """Check that every keyword is a finite real number > 0 (ValueError naming it)."""
    for name, value in values.items():
        finite_number(name, value, 0.0, low_inclusive=False)


def finite_number(
    name: str,
    value,
    low: float | None = None,
    high: float | None = None,
    *,
    low_inclusive: bool = True,
) -> float:
    """``value`` as a float if it is a finite real number in ``[low, high]`` (``(low,
    high]`` when ``low_inclusive`` is False).

    Raises:
        ValueError: naming ``name``, the value and the range.
    """
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise ValueError(f"{name} must be a real number, got {value!r}")
    x = float(value)
    bad = not math.isfinite(x)
    if low is not None:
        bad = bad or (x < low if low_inclusive else x <= low)
    if high is not None:
        bad = bad or x > high
    if bad and low is None and high is None:
        raise ValueError(f"{name} must be a finite number, got {value!r}")
    if bad:
        lo = "-inf" if low is None else f"{low:g}"
        hi = "inf" if high is None else f"{high:g}"
        span = f"{'[' if low_inclusive else '('}{lo}, {hi}]"
        raise ValueError(f"{name} must be a finite number in {span}, got {value!r}")
    return x


def integer(name: str, value, low: int | None = None, high: int | None = None) -> int:
    """``value`` as an int if it is an integer (not a bool, not a float with a fraction)
    in ``[low, high]``.

    Raises:
        ValueError: naming ``name``, the value and the range.
    """
    if isinstance(value, bool):
        raise ValueError(f"{name} must be an integer, got {value!r}")
    if not isinstance(value, numbers.Integral):
        if isinstance(value, numbers.Real) and float(value).is_integer():
            value = int(value)
        else:
            raise ValueError(f"{name} must be an integer, got {value!r}")
    n = int(value)
    if (low is not None and n < low) or (high is not None and n > high):
        lo = "-inf" if low is None else str(low)
        hi = "inf" if high is None else str(high)
        raise ValueError(f"{name} must be an integer in [{lo}, {hi}], got {value!r}")
    return n


def one_of(name: str, value, choices) -> str:
    """``value`` if it is one of ``choices``, else a ValueError listing them."""
    if value not in choices:
        raise ValueError(f"{name} must be one of {sorted(choices)}, got {value!r}")
    return value


__all__ = ["finite_number", "integer", "one_of", "positive_numbers"]
