"""The dense output of a compiled step loop (Radau IIA or DOP853), as scipy's ``OdeSolution``.

Both loops (:mod:`crank_slider.radau_kernel`, :mod:`crank_slider.dop853_kernel`)
return their accepted steps as the step ends ``ts``, each step's start state
``yold`` and its interpolation coefficients; a compiled ``dense_eval`` of the
scheme picks the segment as ``OdeSolution`` does and evaluates its polynomial.
:class:`_CompiledDense` holds them for either scheme: only the coefficients'
shape and the evaluation kernel differ (Radau ``(m, n, 3)``, DOP853 ``(m, 7, n)``).
"""

from __future__ import annotations

import numpy as np

__all__: list[str] = []


class _CompiledDense:
    """scipy's ``OdeSolution`` of a compiled loop's steps, evaluated by its compiled
    ``dense_eval``: call with times (m,) or a scalar (s) to get states (n, m) or (n,).

    Parameters
    ----------
    ts : ndarray, shape (m + 1,)
        Step ends (s), ts[0] the first step's start.
    yold : ndarray, shape (m, n)
        Each step's start state.
    coef : ndarray
        Each step's dense-output coefficients, the scheme's layout (Radau's ``Q``
        (m, n, 3), DOP853's ``F`` (m, 7, n)); also readable and settable as ``qd``
        and ``fd``, the names the two classes this one replaces gave them (their
        constructors, :class:`RadauDense` and :class:`Dop853Dense`, take the
        coefficients under those names).
    kernel : callable
        ``kernel(ts, yold, coef, tt, out)``: the scheme's compiled ``dense_eval``.
    """

    def __init__(self, ts, yold, coef, kernel) -> None:
        self.ts = np.ascontiguousarray(ts, dtype=float)
        self.yold = np.ascontiguousarray(yold, dtype=float)
        self.coef = np.ascontiguousarray(coef, dtype=float)
        self._kernel = kernel

    @property
    def qd(self) -> np.ndarray:
        """The coefficients under RadauDense's name."""
        return self.coef

    @qd.setter
    def qd(self, value) -> None:
        self.coef = np.ascontiguousarray(value, dtype=float)

    @property
    def fd(self) -> np.ndarray:
        """The coefficients under Dop853Dense's name."""
        return self.coef

    @fd.setter
    def fd(self, value) -> None:
        self.coef = np.ascontiguousarray(value, dtype=float)

    @property
    def t_min(self) -> float:
        return float(self.ts[0])

    @property
    def t_max(self) -> float:
        return float(self.ts[-1])

    def step(self, i: int) -> _CompiledDense:
        """The interpolant of step i alone (scipy's per-step dense output), of this class."""
        return type(self)(self.ts[i:i + 2], self.yold[i:i + 1], self.coef[i:i + 1],
                          self._kernel)

    def __call__(self, t) -> np.ndarray:
        a = np.asarray(t, dtype=float)
        tt = np.ascontiguousarray(np.atleast_1d(a))
        out = self._kernel(self.ts, self.yold, self.coef, tt,
                           np.empty((self.yold.shape[1], tt.size)))
        return out[:, 0] if a.ndim == 0 else out


class RadauDense(_CompiledDense):
    """The dense output of Radau steps (:mod:`crank_slider.radau_kernel`): a
    :class:`_CompiledDense` constructed as before it, ``RadauDense(ts, yold, qd,
    kernel)`` (``qd`` Radau's ``Q``, (m, n, 3))."""

    def __init__(self, ts, yold, qd, kernel) -> None:
        super().__init__(ts, yold, qd, kernel)


class Dop853Dense(_CompiledDense):
    """The dense output of DOP853 steps (:mod:`crank_slider.dop853_kernel`): a
    :class:`_CompiledDense` constructed as before it, ``Dop853Dense(ts, yold, fd,
    kernel)`` (``fd`` DOP853's ``F``, (m, 7, n))."""

    def __init__(self, ts, yold, fd, kernel) -> None:
        super().__init__(ts, yold, fd, kernel)
