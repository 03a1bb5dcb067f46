"""Exceptions shared by the parameter classes (kept apart to avoid an import cycle)."""

from __future__ import annotations

__all__ = ["ParameterError"]


class ParameterError(ValueError):
    """A parameter is outside its allowed range (the message names it)."""
