"""Calibrating an engine description from an unfired record: ``calibrate(record, params)``.

What it identifies, from a *motored* record (the engine driven by a
dynamometer, unfired, ``T_load`` the measured dynamometer torque: negative
while it drives) or a *run-down* record (the unfired engine coasting down,
no load unless a ``T_load`` column says otherwise):

1. The TDC phasing of the pressure trace (deg; positive: the recorded trace
   is late, the sign of :attr:`crank_slider.acquisition.AcquisitionSettings.
   pressure_phase_deg`) and its offset (bar), by a polytropic fit around each
   firing TDC (360 + 720 k deg of y1):

       p_rec(theta) = K (V(theta - phase) / V_c)^(-n) + offset,

   K, n, phase, offset fitted together by least squares over
   ``tdc_window_deg`` either side of TDC (default 120: inside IVC..EVO of
   the default engine, 180..540 deg). V(theta) is the engine's own cylinder
   volume (bore, crank, rod, compression ratio). Assumption and bias: one
   exponent for compression and expansion, so a symmetric trace about TDC.
   A real motored engine loses heat and mass (blow-by) near TDC: its peak
   comes 0.5-1 deg before TDC (the thermodynamic loss angle), and this fit
   then reads the trace as *early* by about that angle. Subtract a known
   loss angle from :attr:`Calibration.phase_deg` for such an engine; the
   simulated motored trace (:class:`crank_slider.gas.WiebeDieselPressure`,
   ``firing=False``) has none. A fired record is refused (the fit's
   residual exceeds ``max_residual_bar``).

2. The crankshaft's polar inertia (kg m^2: crank, webs, counterweights,
   gear and flywheel; :attr:`crank_slider.EngineParameters.crankshaft_inertia`)
   from the rigid equation of motion (eq. 30) on the corrected pressure,

       -I_c theta_dd + T_f = J_s(theta) theta_dd + J_s'(theta) theta_d^2 / 2
                             - G_gas(theta, p) - G_grav(theta) + T_load,

   the right-hand side known from the engine file's rod, piston and
   geometry (:class:`observer.p_omega.TabulatedPOmega` with I_c taken out).
   Friction is separated from inertia by frequency: both sides are passed
   through the same zero-phase band-pass over cycle orders ``band_orders``
   (default 6..30 per 720 deg, i.e. 3..15 per revolution), which removes the
   mean friction and its slow change with speed (any friction law of low
   order in speed: c0 + c1 w + c2 w^2 is kept in the regression for the
   within-cycle speed ripple). What the pass band keeps is the compression
   torque's ripple, hundreds of N m, against the friction's own ripple of a
   few N m. Bias, measured on the default engine in a 1432 rpm run-down
   (tests): the part of the friction ripple in phase with theta_dd (Table
   1's ring term is not symmetric about TDC) reads the inertia 0.03 % low
   on the rigid plant in this band (about 1 % low without the band); on the
   elastic plant the total is 0.50 % low (0.68 % before the rod, piston and
   gas terms were taken at the throw angle), the twisting shaft against the
   rigid model. Higher orders meet the shaft's torsion (the error grows as
   (f / f_mode)^2), lower ones the friction ripple.

   theta is the rigid rotation: with y1, y2, y3 recorded, theta_m of
   x_m = Cbar^-1 y (eq. 15) from the nominal model of the engine file at
   factor 1, the rod, piston and gas terms taken at the throw angle
   phi = theta + Phi_1(pin) q1 + Phi_2(pin) q2 (the nominal model's first
   row, eq. 13) (rebuilt with the identified inertia and the fit repeated until
   it changes by less than 1e-4, so that the answer does not depend on the
   start); else the flywheel-end encoder y2 (the flywheel carries most of
   the crank's inertia), else y1 (the gear end twists against the flywheel:
   several % off). Derivatives by three-point finite differences
   (:func:`observer.pipeline.finite_difference_derivatives`; their rounding
   is 1e-8 of theta_dd's RMS even at 0.1 deg per row: 5e-6 against 426
   rad/s^2 at 700 rpm) on rows 0.25-0.5 deg apart or coarser: a record
   finer than 0.25 deg is thinned to every k-th row first
   (:func:`_fit_decimation`), because the
   edge counter's quantization does not stay out of the band at fine rows.
   Measured at 1432 rpm, elastic plant, 80 MHz counter: the band-passed
   theta_dd of y2 is off by 15.5 rad/s^2 RMS at 0.1 deg per row against
   0.31 at 1 deg (of 216), and the fit's half-band spread grows to 7.9 %
   (refused) against 1.4 %; with exact edge times 1.2 % at both spacings.
   Every 5th row of the 0.1-deg record: 1.37 %. The band-pass runs in
   second-order sections: its (b, a) polynomials are unstable in double
   precision from about 0.2 deg per row on (:func:`_band_pass`).

Uncertainties (one standard deviation): for the pressure fit, the
least-squares covariance s^2 (J^T J)^-1 with s^2 the residual variance,
times the residuals' integrated autocorrelation time (so correlated
residuals do not count as independent), or the spread of per-cycle fits
over sqrt(cycles) when that is larger (3 cycles or more). For the inertia,
the same statistical error of the linear regression, combined (root sum of
squares) with half the difference between the fits in the lower and upper
halves of the band: a measure of the separation's model error, which the
statistical error alone would hide.

The identified inertia is put into an engine file by changing the
flywheel's thickness (:func:`with_crankshaft_inertia`): the flywheel is the
part a description most often gets wrong, and nearly all of the crank's
inertia. The pressure correction goes with the engine file as a
``[pressure_correction]`` table of ``calibrated.toml``
(:func:`write_calibrated`, :func:`read_engine_file`); ``crank-slider
estimate --params calibrated.toml`` applies it to the record it reads
(:meth:`PressureCorrection.apply`), and every other command ignores it.

Units: SI inside (rad, Pa, kg m^2); deg and bar in the results' names.
"""

from __future__ import annotations

import dataclasses
import math
import numbers
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np

from crank_slider import CrankSlider, EngineParameters, FrictionParameters
from crank_slider.errors import ParameterError
from crank_slider.params import PRESSURE_CORRECTION_TABLE, read_toml

__all__ = ["calibrate", "Calibration", "CalibrationError", "PressureCorrection",
           "fit_pressure", "fit_inertia", "with_crankshaft_inertia", "read_engine_file",
           "write_calibrated", "PRESSURE_TABLE"]

DEG = math.pi / 180.0
PA_PER_BAR = 1e5
CYCLE_DEG = 720.0
FIRING_TDC_DEG = 360.0
#: name of the table of ``calibrated.toml`` that holds the pressure correction
PRESSURE_TABLE = PRESSURE_CORRECTION_TABLE
#: plausible ranges of the correction (those of the acquisition model)
PHASE_RANGE_DEG = (-5.0, 5.0)
OFFSET_RANGE_BAR = (-5.0, 5.0)
DEFAULT_WINDOW_DEG = 120.0
DEFAULT_BAND = (6.0, 30.0)


class CalibrationError(ParameterError):
    """The record cannot calibrate (fired, too short, bad option): one line naming
    the field or option and its range."""


def _real(name: str, value, lo: float, hi: float, unit: str = "") -> float:
    if isinstance(value, bool) or not isinstance(value, numbers.Real) or not (
            math.isfinite(value) and lo <= value <= hi):
        raise CalibrationError(f"{name} = {value!r} is outside the plausible {lo:g} .. "
                               f"{hi:g}{(' ' + unit) if unit else ''}")
    return float(value)


# ------------------------------------------------------------------ correction
@dataclass(frozen=True)
class PressureCorrection:
    """A bench's pressure phasing and offset, and how to take them out of a record.

    Attributes
    ----------
    phase_deg : float
        Crank degrees by which the recorded trace is late [-5, 5] (the sign of
        ``AcquisitionSettings.pressure_phase_deg``).
    offset_bar : float
        Offset added to the true absolute pressure by the bench, bar [-5, 5].
    """

    phase_deg: float = 0.0
    offset_bar: float = 0.0

    def __post_init__(self) -> None:
        object.__setattr__(self, "phase_deg",
                           _real("phase_deg", self.phase_deg, *PHASE_RANGE_DEG, "deg"))
        object.__setattr__(self, "offset_bar",
                           _real("offset_bar", self.offset_bar, *OFFSET_RANGE_BAR, "bar"))

    def corrected_pressure(self, t, y1, p_cyl) -> np.ndarray:
        """p_true(theta) = p_rec(theta + phase) - offset, Pa, shape (n,).

        The shift in angle is made in time (t + phase / theta_dot, theta_dot
        from finite differences of y1, rad/s), so rows need not be uniform in
        angle; the pressure is a cubic spline over t; rows whose shifted
        time falls outside the record take the end rows' values.

        Parameters
        ----------
        t : ndarray, shape (n,)
            s, increasing.
        y1 : ndarray, shape (n,)
            rad.
        p_cyl : ndarray, shape (n,)
            Recorded absolute pressure, Pa.
        """
        from scipy.interpolate import CubicSpline

        from .pipeline import finite_difference_derivatives

        t = np.asarray(t, dtype=float)
        p = np.asarray(p_cyl, dtype=float)
        w, _ = finite_difference_derivatives(t, np.asarray(y1, dtype=float))
        if np.any(w <= 0):
            raise CalibrationError("record: the crank does not turn forward at every row "
                                   "(y1 must increase); the pressure cannot be re-phased")
        ts = np.clip(t + self.phase_deg * DEG / w, t[0], t[-1])
        return CubicSpline(t, p)(ts) - self.offset_bar * PA_PER_BAR

    def apply(self, record):
        """A copy of a :class:`crank_slider.records.BenchRecord` with the corrected
        pressure (:meth:`corrected_pressure`); other channels unchanged."""
        if self.phase_deg == 0.0 and self.offset_bar == 0.0:
            return record
        p = self.corrected_pressure(record.t, record.y1, record.p_cyl)
        src = (f"{record.source or 'record'} (pressure corrected: phase "
               f"{self.phase_deg:+.4g} deg, offset {self.offset_bar:+.4g} bar)")
        return dataclasses.replace(record, p_cyl=p, source=src)

    def to_dict(self) -> dict[str, float]:
        return {"phase_deg": self.phase_deg, "offset_bar": self.offset_bar}

    @classmethod
    def from_dict(cls, data: dict, *, source: str = PRESSURE_TABLE) -> PressureCorrection:
        if not isinstance(data, dict):
            raise CalibrationError(f"{source}: must be a table with phase_deg and offset_bar")
        unknown = set(data) - {"phase_deg", "offset_bar"}
        if unknown:
            raise CalibrationError(f"{source}: unknown key(s) {', '.join(sorted(unknown))}; "
                                   "known: offset_bar, phase_deg")
        try:
            return cls(**data)
        except CalibrationError as exc:
            raise CalibrationError(f"{source}: {exc}") from None


# ------------------------------------------------------------------ engine files
def with_crankshaft_inertia(params: EngineParameters, inertia: float) -> EngineParameters:
    """The engine with its crankshaft's polar inertia set to ``inertia`` (kg m^2),
    by changing the flywheel's thickness (the inertia is linear in it).

    Raises :class:`CalibrationError` when the thickness this needs is outside
    the plausible flywheel_thickness range of :data:`crank_slider.params.RANGES`.
    """
    from crank_slider.params import RANGES

    target = _real("crankshaft_inertia", inertia, 1e-4, 100.0, "kg m^2")
    t0 = params.flywheel_thickness
    i0 = params.crankshaft_inertia
    slope = (params.replace(flywheel_thickness=1.1 * t0).crankshaft_inertia - i0) / (0.1 * t0)
    t_new = t0 + (target - i0) / slope
    lo, hi = RANGES["flywheel_thickness"][:2]
    if not lo <= t_new <= hi:
        i_lo, i_hi = i0 + (lo - t0) * slope, i0 + (hi - t0) * slope
        raise CalibrationError(
            f"crankshaft_inertia = {target:.6g} kg m^2 needs a flywheel {t_new * 1e3:.4g} mm "
            f"thick, outside the plausible {lo * 1e3:g} .. {hi * 1e3:g} mm (this engine's "
            f"crankshaft can have {i_lo:.4g} .. {i_hi:.4g} kg m^2)")
    return params.replace(flywheel_thickness=float(t_new))


def read_engine_file(path: str | os.PathLike[str]
                     ) -> tuple[EngineParameters, PressureCorrection | None]:
    """An engine file (TOML, SI units), with the ``[pressure_correction]`` table
    of a ``calibrated.toml`` if it has one.

    Returns
    -------
    (EngineParameters, PressureCorrection or None)
    """
    data = read_toml(path)
    corr = data.pop(PRESSURE_TABLE, None)
    correction = (None if corr is None else
                  PressureCorrection.from_dict(corr, source=f"{path}: [{PRESSURE_TABLE}]"))
    return EngineParameters.from_dict(data, source=str(path)), correction


def write_calibrated(path: str | os.PathLike[str], params: EngineParameters,
                     correction: PressureCorrection | None = None, *,
                     header: str = "") -> Path:
    """Write an engine file (as :meth:`EngineParameters.to_toml`) with the pressure
    correction as a ``[pressure_correction]`` table, atomically."""
    import tomli_w

    from crank_slider._io import atomic_write_text

    doc = params.to_dict()
    if correction is not None:
        doc[PRESSURE_TABLE] = correction.to_dict()
    text = ("# Engine parameters for crank_slider, SI units (m, kg, kg m^2, Pa, m/s^2).\n"
            f"# [{PRESSURE_TABLE}]: the bench's pressure phasing (deg, trace late) and "
            "offset (bar);\n# crank-slider estimate --params takes this file and corrects "
            "the record's pressure.\n" + header + tomli_w.dumps(doc))
    return atomic_write_text(Path(path), text)


# ------------------------------------------------------------------ result
@dataclass(frozen=True)
class Calibration:
    """What :func:`calibrate` identified, each value with one standard deviation.

    Attributes
    ----------
    crankshaft_inertia, crankshaft_inertia_stderr : float
        kg m^2.
    phase_deg, phase_stderr_deg : float
        Pressure trace phasing, crank deg (positive: late).
    offset_bar, offset_stderr_bar : float
        Pressure offset, bar.
    polytropic_exponent : float
        The fit's n (dimensionless).
    start_inertia : float
        The engine file's crankshaft inertia, kg m^2.
    settings : dict
        Every setting that made the result.
    diagnostics : dict
        Residuals, rows and cycles used, the sub-band fits, iterations.
    """

    crankshaft_inertia: float
    crankshaft_inertia_stderr: float
    phase_deg: float
    phase_stderr_deg: float
    offset_bar: float
    offset_stderr_bar: float
    polytropic_exponent: float
    start_inertia: float
    settings: dict = field(default_factory=dict)
    diagnostics: dict = field(default_factory=dict)

    @property
    def pressure_correction(self) -> PressureCorrection:
        return PressureCorrection(self.phase_deg, self.offset_bar)

    def apply(self, params: EngineParameters) -> EngineParameters:
        """``params`` with the identified crankshaft inertia
        (:func:`with_crankshaft_inertia`: the flywheel's thickness changes)."""
        return with_crankshaft_inertia(params, self.crankshaft_inertia)

    def correct_record(self, record):
        """The record with the identified phasing and offset taken out of its
        pressure (:meth:`PressureCorrection.apply`)."""
        return self.pressure_correction.apply(record)

    def to_dict(self) -> dict[str, Any]:
        """Plain values for ``calibration.toml`` (units in the keys)."""
        return {
            "crankshaft_inertia": {"value_kg_m2": self.crankshaft_inertia,
                                   "stderr_kg_m2": self.crankshaft_inertia_stderr,
                                   "start_kg_m2": self.start_inertia,
                                   "change_percent": 100.0 * (self.crankshaft_inertia
                                                              / self.start_inertia - 1.0)},
            "pressure_phase": {"value_deg": self.phase_deg, "stderr_deg": self.phase_stderr_deg,
                               "sign": "positive: the recorded trace is late"},
            "pressure_offset": {"value_bar": self.offset_bar,
                                "stderr_bar": self.offset_stderr_bar},
            "polytropic_exponent": self.polytropic_exponent,
            "settings": _plain(self.settings),
            "diagnostics": _plain(self.diagnostics),
        }


def _plain(v):
    if isinstance(v, dict):
        return {str(k): _plain(x) for k, x in v.items() if x is not None}
    if isinstance(v, (list, tuple, np.ndarray)):
        return [_plain(x) for x in v]
    if isinstance(v, (np.floating, np.integer)):
        return v.item()
    return v


# ------------------------------------------------------------------ statistics
def _autocorrelation_time(r: np.ndarray, max_lag: int = 2000) -> float:
    """Integrated autocorrelation time 1 + 2 sum rho_k (initial positive sequence), >= 1."""
    r = np.asarray(r, dtype=float) - np.mean(r)
    n = r.size
    var = float(np.dot(r, r)) / n
    if n < 4 or var == 0.0:
        return 1.0
    f = np.fft.rfft(r, 2 * n)
    acf = np.fft.irfft(f * np.conj(f))[: min(n, max_lag)] / (var * n)
    tau = 1.0
    for k in range(1, acf.size):
        if acf[k] <= 0.0:
            break
        tau += 2.0 * acf[k]
    return max(1.0, tau)


# ------------------------------------------------------------------ pressure fit
def _tdc_windows(y1: np.ndarray, window_rad: float) -> list[np.ndarray]:
    """Row indices within ``window_rad`` of each firing TDC whose window the record
    covers whole."""
    out = []
    k0 = math.floor((y1[0] - FIRING_TDC_DEG * DEG) / (CYCLE_DEG * DEG))
    k1 = math.ceil((y1[-1] - FIRING_TDC_DEG * DEG) / (CYCLE_DEG * DEG))
    for k in range(k0, k1 + 1):
        tdc = (FIRING_TDC_DEG + CYCLE_DEG * k) * DEG
        if y1[0] <= tdc - window_rad and y1[-1] >= tdc + window_rad:
            out.append(np.flatnonzero(np.abs(y1 - tdc) <= window_rad))
    return out


def _polytropic(theta, x, volume, v_c):
    phase, offset_bar, k_bar, n = x
    return k_bar * (volume(theta - phase) / v_c) ** (-n) + offset_bar


def _fit_polytropic(theta, p_bar, volume, v_c):
    """Least squares of p = K (V(theta - phase)/Vc)^-n + offset (bar, rad); returns
    (x, residuals, jacobian)."""
    from scipy.optimize import least_squares

    # start: phase 0, n 1.35, K and offset from the linear problem
    v = (volume(theta) / v_c) ** (-1.35)
    a = np.column_stack([v, np.ones_like(v)])
    (k0, off0), *_ = np.linalg.lstsq(a, p_bar, rcond=None)
    x0 = np.array([0.0, off0, k0, 1.35])

    def res(x):
        return _polytropic(theta, x, volume, v_c) - p_bar

    sol = least_squares(res, x0, method="lm", x_scale=[1e-3, 0.1, 10.0, 0.01],
                        xtol=1e-14, ftol=1e-14, gtol=1e-14, max_nfev=2000)
    if not sol.success or not np.all(np.isfinite(sol.x)):
        raise CalibrationError(f"record: the polytropic fit of the pressure around TDC did "
                               f"not converge ({sol.message})")
    return sol.x, sol.fun, sol.jac


def fit_pressure(record, params: EngineParameters, *,
                 tdc_window_deg: float = DEFAULT_WINDOW_DEG,
                 max_residual_bar: float | None = None) -> dict[str, Any]:
    """TDC phasing (deg) and offset (bar) of a motored record's pressure trace.

    The polytropic fit of the module docstring over ``tdc_window_deg`` [10,
    170] deg either side of every firing TDC the record covers whole.

    Parameters
    ----------
    record : crank_slider.records.BenchRecord
        Unfired; y1 in rad (0 at gas-exchange TDC), p_cyl absolute in Pa.
    params : EngineParameters
        Bore, crank radius, rod length and compression ratio give V(theta).
    tdc_window_deg : float
        Half-width of the fitted window, crank deg.
    max_residual_bar : float, optional
        Largest RMS residual of a motored trace, bar (default 1 % of the
        fitted peak pressure); a larger one means a fired record (refused).

    Returns
    -------
    dict
        ``phase_deg``, ``phase_stderr_deg``, ``offset_bar``,
        ``offset_stderr_bar``, ``polytropic_exponent``, ``residual_rms_bar``,
        ``cycles``, ``rows``, ``per_cycle`` (phase_deg and offset_bar lists).
    """
    from crank_slider.gas import WiebeDieselPressure

    window = _real("tdc_window_deg", tdc_window_deg, 10.0, 170.0, "deg") * DEG
    y1 = np.asarray(record.y1, dtype=float)
    p_bar = np.asarray(record.p_cyl, dtype=float) / PA_PER_BAR
    windows = _tdc_windows(y1, window)
    if not windows:
        raise CalibrationError(
            f"record: no firing TDC (360 + 720 k deg of y1) with {tdc_window_deg:g} deg of "
            f"record on both sides (y1 spans {y1[0] / DEG:.1f} .. {y1[-1] / DEG:.1f} deg); "
            "record at least one whole cycle around it or narrow tdc_window_deg")
    gas = WiebeDieselPressure.for_engine(params, firing=False)
    volume, v_c = gas.volume, gas.clearance_volume
    idx = np.concatenate(windows)
    th, pb = y1[idx], p_bar[idx]
    x, r, jac = _fit_polytropic(th, pb, volume, v_c)
    rms = float(np.sqrt(np.mean(r**2)))
    peak = float(_polytropic(x[0] + FIRING_TDC_DEG * DEG, x, volume, v_c))
    limit = 0.01 * peak if max_residual_bar is None else _real(
        "max_residual_bar", max_residual_bar, 0.0, 50.0, "bar")
    if rms > limit:
        raise CalibrationError(
            f"record: the pressure does not follow one polytropic compression and expansion "
            f"around TDC (RMS residual {rms:.3g} bar > max_residual_bar {limit:.3g} bar): a "
            "fired record? calibrate needs a motored or run-down (unfired) record")
    tau = float(np.mean([_autocorrelation_time(r[sum(map(len, windows[:i])):][:len(w)])
                         for i, w in enumerate(windows)]))
    s2 = float(np.sum(r**2)) / max(1, r.size - 4)
    try:
        cov = s2 * tau * np.linalg.inv(jac.T @ jac)
        se = np.sqrt(np.clip(np.diag(cov), 0.0, None))
    except np.linalg.LinAlgError:
        se = np.full(4, np.inf)
    per_phase, per_offset = [], []
    if len(windows) > 1:
        for w in windows:
            xi, _, _ = _fit_polytropic(y1[w], p_bar[w], volume, v_c)
            per_phase.append(float(xi[0] / DEG))
            per_offset.append(float(xi[1]))
    se_phase, se_off = float(se[0] / DEG), float(se[1])
    if len(windows) >= 3:
        m = math.sqrt(len(windows))
        se_phase = max(se_phase, float(np.std(per_phase, ddof=1)) / m)
        se_off = max(se_off, float(np.std(per_offset, ddof=1)) / m)
    return {"phase_deg": float(x[0] / DEG), "phase_stderr_deg": se_phase,
            "offset_bar": float(x[1]), "offset_stderr_bar": se_off,
            "polytropic_exponent": float(x[3]), "residual_rms_bar": rms,
            "residual_autocorrelation_rows": tau, "cycles": len(windows),
            "rows": int(idx.size), "per_cycle": {"phase_deg": per_phase,
                                                 "offset_bar": per_offset}}


# ------------------------------------------------------------------ inertia fit
def _record_load(record, load) -> np.ndarray:
    t_load = getattr(record, "t_load", None)
    n = len(record.t)
    if t_load is not None:
        if load is not None:
            raise CalibrationError("load: the record has a T_load column; leave load unset")
        return np.asarray(t_load, dtype=float)
    if load is None:
        raise CalibrationError("load: the record has no T_load column: give the constant "
                               "load torque in N m (positive resisting; 0 for a run-down)")
    return np.full(n, _real("load", load, -1000.0, 1000.0, "N m"))


def _angles(record, params: EngineParameters, source: str) -> tuple[np.ndarray, np.ndarray]:
    """(theta, throw angle) in rad, shape (n,) each: the rigid rotation, and the crank
    throw's angle phi = theta + Phi_1(pin) q1 + Phi_2(pin) q2 at which the rod,
    piston and gas act (eq. 13); the same angle unless ``source`` is "modal"."""
    if source == "modal":
        from .nominal import NominalModel

        nom = NominalModel(params.replace(friction=FrictionParameters()), factor=1.0)
        y = np.column_stack([record.y1, record.y2, record.y3])
        z = np.asarray(nom.measured_states(y), dtype=float)
        return z[:, 0].copy(), np.array([nom.throw_angle(x) for x in z])
    th = np.asarray(getattr(record, source), dtype=float)
    return th, th


def _band_pass(band, rows_per_cycle: float) -> np.ndarray:
    """The fit's zero-phase band-pass: a 4th-order Butterworth over ``band``
    (orders per cycle) as second-order sections, shape (4, 6).

    Second-order sections, not the transfer-function polynomials (b, a):
    the band's edges sit at 6 / 3600 of the Nyquist frequency at 0.1 deg per
    row, and there the 9 coefficients of ``a`` cannot hold the poles (all
    within 2.5 % of z = 1, the slowest 0.0014 inside the unit circle) in
    double precision: rounding alone moves the
    largest pole modulus to 1.011 (1.015 for the lower half-band), the filter
    is unstable and its output grows to 1e82 over two cycles. The fit then
    gave -0.10 kg m^2 on the default engine at 700 rpm, and any 1e-16 change
    of the record a different number (-4.6 .. 5.5 in 60 one-ulp perturbations;
    one, 0.279 +- 0.010, passed the plausibility gate). Already at 0.2 deg
    the half-band fits were off. In sections every pole is a root of its own
    quadratic: the same fit gives 0.26070 at 0.1 deg and 0.26086 at 1 deg
    (the plant's 0.25722; sos and (b, a) agree to 1e-8 at 1 deg per row).
    """
    from scipy.signal import butter

    nyq = rows_per_cycle / 2.0
    lo, hi = band
    return butter(4, [lo / nyq, hi / nyq], btype="band", output="sos")


def _band_fit(a_col, k_col, w, band, rows_per_cycle, trim):
    """-I theta_dd + c1 (w - wm) + c2 (w - wm)^2 = K, band-passed (:func:`_band_pass`);
    returns (I, stderr, residual RMS), kg m^2, kg m^2, N m."""
    from scipy.signal import sosfiltfilt

    wm = float(np.mean(w))
    cols = np.column_stack([-a_col, w - wm, (w - wm) ** 2])
    sos = _band_pass(band, rows_per_cycle)
    af = sosfiltfilt(sos, cols, axis=0)
    kf = sosfiltfilt(sos, k_col)
    sl = slice(trim, k_col.size - trim)
    af, kf = af[sl], kf[sl]
    scale = np.sqrt(np.mean(af**2, axis=0))
    scale[scale == 0] = 1.0
    x, *_ = np.linalg.lstsq(af / scale, kf, rcond=1e-10)
    x = x / scale
    r = kf - af @ x
    # a band-passed residual has about 2 (hi - lo) / rows_per_cycle independent
    # values per row; its autocorrelation time says the same, measured
    tau = _autocorrelation_time(r)
    s2 = float(np.sum(r**2)) / max(1, r.size - 3)
    try:
        cov = s2 * tau * np.linalg.inv(af.T @ af)
        se = float(math.sqrt(max(cov[0, 0], 0.0)))
    except np.linalg.LinAlgError:
        se = math.inf
    return float(x[0]), se, float(np.sqrt(np.mean(r**2)))


def _band_layout(t: np.ndarray, y1: np.ndarray, band_orders) -> tuple[float, float, float, int]:
    """(lo, hi, rows per cycle, trim rows) of the inertia fit's band-pass, checked
    against the record (its rows per 720 deg and its length)."""
    rows_per_cycle = t.size / ((y1[-1] - y1[0]) / (CYCLE_DEG * DEG))
    try:
        lo, hi = (float(v) for v in band_orders)
    except (TypeError, ValueError):
        raise CalibrationError(f"band_orders must be two numbers (orders per cycle), got "
                               f"{band_orders!r}") from None
    top = rows_per_cycle / 4.0
    if not (math.isfinite(lo) and math.isfinite(hi) and 1.0 <= lo < hi <= top):
        raise CalibrationError(f"band_orders = ({lo:g}, {hi:g}) must satisfy 1 <= lo < hi <= "
                               f"{top:.4g} orders per cycle (a quarter of the record's "
                               f"{rows_per_cycle:.4g} rows per cycle)")
    trim = int(math.ceil(2.0 * rows_per_cycle / lo))  # two periods of the lowest order
    if t.size - 2 * trim < rows_per_cycle:
        raise CalibrationError(
            f"record: {t.size} rows; the band-pass needs {2 * trim} rows of lead-in and "
            f"one cycle ({rows_per_cycle:.0f} rows) more: record "
            f"{(2 * trim + rows_per_cycle) / rows_per_cycle:.1f} cycles or more, or raise the "
            "band's lower order")
    return lo, hi, rows_per_cycle, trim


#: the inertia fit thins a record to every k-th row, the largest k that leaves at least
#: this many rows per 720 deg (0.5 deg a row): rows finer than 0.25 deg are thinned
#: to 0.25-0.5 deg (:func:`_fit_decimation`)
FIT_MIN_ROWS_PER_CYCLE = 1440.0


def _fit_decimation(rows_per_cycle: float) -> int:
    """k >= 1: the inertia fit uses every k-th row, the largest k that leaves at
    least ``FIT_MIN_ROWS_PER_CYCLE`` rows per cycle, i.e. rows at most 0.5 deg
    apart (0.1 deg per row: every 5th; 0.05 deg: every 10th; 0.25 deg and
    coarser: every row).

    Three-point theta_dd amplifies the edge counter's time quantization as
    1 / dt^2, and at fine rows it does not stay out of the fit's band (module
    docstring, item 2: at 0.1 deg per row and 80 MHz the half-band spread was
    7.9 % against 1.4 % at 1 deg). 0.5 deg rather than 1: the three-point
    theta_dd of k rad a row is low by k^2 / 12, 0.14 % at the band's top order
    (30 per cycle) at 0.5 deg against 0.57 % at 1 deg.
    """
    return max(1, int(rows_per_cycle // FIT_MIN_ROWS_PER_CYCLE))


def _inertia_regression(t, th, phi, p_gas, t_load, tab, i_start, band, rows_per_cycle, trim):
    """One band-passed fit of the crank inertia on given angles: (I, stderr,
    residual RMS, I of the lower half-band, I of the upper half-band, k), on
    every k-th row (:func:`_fit_decimation`)."""
    from .pipeline import finite_difference_derivatives

    k_rows = _fit_decimation(rows_per_cycle)
    if k_rows > 1:
        t, th, phi, p_gas = t[::k_rows], th[::k_rows], phi[::k_rows], p_gas[::k_rows]
        t_load = t_load[::k_rows] if np.ndim(t_load) else t_load
        rows_per_cycle = rows_per_cycle / k_rows
        trim = int(math.ceil(trim / k_rows))
    w, a = finite_difference_derivatives(t, th)
    wp, ap = finite_difference_derivatives(t, phi)
    if np.any(w <= 0) or np.any(wp <= 0):
        raise CalibrationError("record: the crank speed is not positive at every row "
                               "(an engine turning forward is needed)")
    # the nominal model's first row (eq. 13): I_c theta_dd + J_s(phi) phi_dd
    # + J_s'(phi) phi_d^2 / 2 = G(phi, p) - T_load + T_f; the tables' J holds
    # I_c, taken out again at phi_dd
    k = np.asarray(tab(phi, wp, ap, p_gas, t_load)) - i_start * ap
    lo, hi = band
    new, stat, res_rms = _band_fit(a, k, w, (lo, hi), rows_per_cycle, trim)
    mid = math.sqrt(lo * hi)
    i_lo = _band_fit(a, k, w, (lo, mid), rows_per_cycle, trim)[0]
    i_hi = _band_fit(a, k, w, (mid, hi), rows_per_cycle, trim)[0]
    return new, stat, res_rms, i_lo, i_hi, k_rows


def _inertia_uncertainty(stat: float, i_lo: float, i_hi: float) -> tuple[float, float]:
    """(half-band spread, standard uncertainty) of an inertia fit, kg m^2: half the
    difference of the two half-band fits, and its root sum of squares with the
    regression's standard error ``stat`` (what :func:`fit_inertia` reports as
    ``band_spread`` and ``stderr``)."""
    spread = 0.5 * abs(i_lo - i_hi)
    return spread, math.hypot(stat, spread)


def fit_inertia(record, params: EngineParameters, *, load: float | None = None,
                angle: Literal["auto", "modal", "y2", "y1"] = "auto",
                band_orders: tuple[float, float] = DEFAULT_BAND,
                max_iterations: int = 4, tol: float = 1e-4) -> dict[str, Any]:
    """The crankshaft's polar inertia from an unfired record whose pressure is
    already corrected (module docstring, item 2).

    Parameters
    ----------
    record : crank_slider.records.BenchRecord
        t s, y1 (y2, y3) rad, p_cyl absolute Pa (corrected), T_load N m.
    params : EngineParameters
        The engine file: rod, piston and geometry are taken as right.
    load : float, optional
        Constant load torque in N m when the record has no T_load column.
    angle : {"auto", "modal", "y2", "y1"}
        Which angle is the rigid rotation ("auto": modal with y1, y2, y3,
        else y2, else y1).
    band_orders : (float, float)
        Pass band in orders per engine cycle (720 deg), 1 <= lo < hi <= a
        quarter of the rows per cycle.
    max_iterations : int
        Nominal-model rebuilds for ``angle="modal"`` [1, 10].
    tol : float
        Relative change of the inertia that ends the iterations.

    Returns
    -------
    dict
        ``crankshaft_inertia`` and ``stderr`` (kg m^2), ``statistical`` and
        ``band_spread`` parts, ``sub_bands`` (the two half-band fits),
        ``angle``, ``iterations``, ``residual_rms_N_m``, ``rows`` (rows
        fitted, after the lead-in trim), ``rows_per_cycle`` (the record's),
        ``row_step`` (the fit used every ``row_step``-th row:
        :func:`_fit_decimation`).
    """
    from .p_omega import TabulatedPOmega

    if angle == "auto":
        angle = ("modal" if record.y2 is not None and record.y3 is not None
                 else "y2" if record.y2 is not None else "y1")
    if angle not in ("modal", "y2", "y1"):
        raise CalibrationError(f"angle must be 'auto', 'modal', 'y2' or 'y1', got {angle!r}")
    if angle == "modal" and (record.y2 is None or record.y3 is None):
        raise CalibrationError("angle = 'modal' needs y1, y2 and y3 in the record")
    if angle == "y2" and record.y2 is None:
        raise CalibrationError("angle = 'y2' needs the flywheel-end encoder y2 in the record")
    if isinstance(max_iterations, bool) or not isinstance(max_iterations, numbers.Integral) \
            or not 1 <= max_iterations <= 10:
        raise CalibrationError(f"max_iterations = {max_iterations!r} must be an integer "
                               "from 1 to 10")
    t = np.asarray(record.t, dtype=float)
    lo, hi, rows_per_cycle, trim = _band_layout(t, np.asarray(record.y1, dtype=float),
                                                band_orders)
    t_load = _record_load(record, load)
    base = params.replace(friction=FrictionParameters())
    tab = TabulatedPOmega(CrankSlider(base, elastic=False))
    i_start = base.crankshaft_inertia
    p_gas = np.asarray(record.p_cyl, dtype=float) - base.crankcase_pressure
    current = base
    inertia = i_start
    history = []
    for _ in range(max_iterations):
        th, phi = _angles(record, current, angle)
        new, stat, res_rms, i_lo, i_hi, k_rows = _inertia_regression(
            t, th, phi, p_gas, t_load, tab, i_start, (lo, hi), rows_per_cycle, trim)
        mid = math.sqrt(lo * hi)
        history.append(new)
        change = abs(new - inertia) / inertia
        inertia = new
        if angle != "modal" or change < tol:
            break
        current = with_crankshaft_inertia(base, inertia)
    spread, stderr = _inertia_uncertainty(stat, i_lo, i_hi)
    return {"crankshaft_inertia": inertia, "stderr": stderr,
            "statistical": stat, "band_spread": spread,
            "sub_bands": {"orders": [[lo, mid], [mid, hi]], "inertia_kg_m2": [i_lo, i_hi]},
            "angle": angle, "iterations": len(history), "history_kg_m2": history,
            "residual_rms_N_m": res_rms,
            "rows": int(len(range(0, t.size, k_rows)) - 2 * math.ceil(trim / k_rows)),
            "rows_per_cycle": rows_per_cycle, "row_step": k_rows}


# ------------------------------------------------------------------ calibrate
def _record_kind(record, kind: str) -> tuple[str, float]:
    t = np.asarray(record.t, dtype=float)
    y1 = np.asarray(record.y1, dtype=float)
    n = max(3, t.size // 10)
    w_a = (y1[n] - y1[0]) / (t[n] - t[0])
    w_b = (y1[-1] - y1[-1 - n]) / (t[-1] - t[-1 - n])
    drop = float(1.0 - w_b / w_a)
    if kind == "auto":
        kind = "run-down" if drop > 0.02 else "motored"
    elif kind not in ("motored", "run-down"):
        raise CalibrationError(f"kind must be 'auto', 'motored' or 'run-down', got {kind!r}")
    return kind, drop


def calibrate(record, params: EngineParameters, *, load: float | None = None,
              kind: Literal["auto", "motored", "run-down"] = "auto",
              tdc_window_deg: float = DEFAULT_WINDOW_DEG,
              band_orders: tuple[float, float] = DEFAULT_BAND,
              angle: Literal["auto", "modal", "y2", "y1"] = "auto",
              max_residual_bar: float | None = None) -> Calibration:
    """Crankshaft inertia, pressure phasing and offset from an unfired record.

    Parameters
    ----------
    record : crank_slider.records.BenchRecord
        A motored or run-down record (no combustion): t s, y1 rad (0 at
        gas-exchange TDC), p_cyl absolute Pa, y2 / y3 rad if recorded, T_load
        N m. At least 1.5 engine cycles (3 or more give per-cycle spreads).
    params : EngineParameters
        The engine file to calibrate (rod, piston, geometry taken as right).
    load : float, optional
        Constant load in N m (positive resisting) when the record has no
        T_load column; a run-down without one is taken at 0.
    kind : {"auto", "motored", "run-down"}
        "motored": driven at a steady speed, T_load (or load) needed;
        "run-down": coasting, load 0 unless given. "auto": a run-down if the
        speed falls by more than 2 % over the record. The equations are the
        same; the kind sets the default load and is reported.
    tdc_window_deg, max_residual_bar
        As for :func:`fit_pressure`.
    band_orders, angle
        As for :func:`fit_inertia`.

    Returns
    -------
    Calibration
    """
    if not isinstance(params, EngineParameters):
        raise TypeError(f"params must be EngineParameters, got {type(params).__name__}")
    kind, drop = _record_kind(record, kind)
    if record.t_load is None and load is None:
        if kind == "motored":
            raise CalibrationError("load: a motored record needs the dynamometer torque: a "
                                   "T_load column or load in N m (negative while driving)")
        load = 0.0
    pres = fit_pressure(record, params, tdc_window_deg=tdc_window_deg,
                        max_residual_bar=max_residual_bar)
    corr = PressureCorrection(pres["phase_deg"], pres["offset_bar"])
    corrected = corr.apply(record)
    inert = fit_inertia(corrected, params, load=load, angle=angle, band_orders=band_orders)
    settings = {"kind": kind, "tdc_window_deg": float(tdc_window_deg),
                "band_orders_per_cycle": [float(v) for v in band_orders],
                "angle": inert["angle"], "load_N_m": load,
                "max_residual_bar": max_residual_bar,
                "record": {"source": str(getattr(record, "source", "")), "rows": len(record.t),
                           "mean_speed_rpm": record.mean_speed * 30.0 / math.pi,
                           "speed_drop_percent": 100.0 * drop},
                "inertia_applied_as": "flywheel_thickness"}
    diag = {"pressure": {k: v for k, v in pres.items()
                         if k not in ("phase_deg", "phase_stderr_deg", "offset_bar",
                                      "offset_stderr_bar", "polytropic_exponent")},
            "inertia": {k: v for k, v in inert.items() if k not in ("crankshaft_inertia",
                                                                    "stderr")}}
    return Calibration(inert["crankshaft_inertia"], inert["stderr"], pres["phase_deg"],
                       pres["phase_stderr_deg"], pres["offset_bar"], pres["offset_stderr_bar"],
                       pres["polytropic_exponent"], params.crankshaft_inertia, settings, diag)
