"""One range check for every number the toolkit takes from a user (files, arguments).

A value is refused unless it is a real number (not text, not a bool, not a
container), finite, representable as a float (a 400-digit integer is not) and
inside its documented *plausible* range; the message is one line that names
the field, the range and the unit.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from .errors import ParameterError

__all__ = ["check_in_range", "show_value"]

_NUMBER_TYPES = (int, float, np.integer, np.floating)


def show_value(value: Any, limit: int = 40) -> str:
    """A short, safe text for a value in a message (never a huge or recursive repr)."""
    if isinstance(value, bool):
        return repr(value)
    if isinstance(value, int | np.integer) and not isinstance(value, bool):
        n = abs(int(value))
        # str() of an int over 4300 digits raises: estimate those from the bits
        digits = len(str(n)) if n.bit_length() < 13000 else int(n.bit_length() * 0.30103)
        if digits > 20:
            return f"an integer of about {digits} digits"
        return repr(int(value))
    if isinstance(value, float | np.floating):
        return repr(float(value))
    if isinstance(value, str):
        text = value if len(value) <= limit else value[:limit] + "..."
        return f"the text {text!r}"
    if isinstance(value, dict):
        return "a table"
    if isinstance(value, list | tuple):
        return f"an array of {len(value)} item(s)"
    return f"a {type(value).__name__}"


def check_in_range(name: str, value: Any, lo: float, hi: float, unit: str = "", *,
                   lo_open: bool = False, hi_open: bool = False,
                   error: type[Exception] = ParameterError, what: str = "") -> float:
    """``value`` as a float if it is a real number in the range, else ``error``.

    Parameters
    ----------
    name : str
        Field or option name for the message.
    value : object
        The value to check.
    lo, hi : float
        Range limits (in ``unit``); ``-inf`` / ``inf`` for none.
    unit : str
        Unit of the value, for the message.
    lo_open, hi_open : bool
        Exclude the limit itself.
    error : exception class
        Raised on a bad value (default :class:`ParameterError`).
    what : str
        Why this range, appended to the message in parentheses.
    """
    u = f" {unit}" if unit else ""
    rng = f"{'(' if lo_open else '['}{lo:g}, {hi:g}{')' if hi_open else ']'}{u}"
    why = f" ({what})" if what else ""
    if isinstance(value, bool) or not isinstance(value, _NUMBER_TYPES):
        raise error(f"{name} must be a number in {rng}{why}, got {show_value(value)}")
    try:
        x = float(value)
    except (OverflowError, ValueError, TypeError):
        raise error(f"{name} must be a number in {rng}{why}, got {show_value(value)}") from None
    if not math.isfinite(x):
        raise error(f"{name} must be finite, in {rng}{why}, got {x!r}")
    below = x <= lo if lo_open else x < lo
    above = x >= hi if hi_open else x > hi
    if below or above:
        raise error(f"{name} must be in {rng}{why}, got {show_value(value)}")
    return x
