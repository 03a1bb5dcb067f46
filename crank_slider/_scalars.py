"""One check shared by the scalar fast paths of the gas and friction models."""

from __future__ import annotations

import numpy as np

_SCALAR_TYPES = (float, int, np.floating, np.integer)


def as_scalar(value: object) -> float | None:
    """`value` as a Python float if it is a real scalar or 0-d array, else None.

    The float is the value ``np.asarray(value, dtype=float)`` would hold.
    """
    if isinstance(value, _SCALAR_TYPES) or (
        type(value) is np.ndarray and value.ndim == 0 and value.dtype.kind in "biuf"
    ):
        try:
            return float(value)  # type: ignore[arg-type]
        except (TypeError, ValueError, OverflowError):
            return None
    return None
