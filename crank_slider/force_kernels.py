"""Compiled applied-force kernels: gas, load and friction at one state, each formula once.

The plant's applied forces (eq. 6-7: gas and the ring and skirt friction on
the piston, the load at the flywheel, the valve train at the crank gear, the
auxiliaries and loaded bearings half at each main journal) reduce, at one
state, to 14 scalars. :func:`applied_scalars` computes them from a packed
float64 description of the forcing (:func:`compile_forcing`), in plain Python
that numba compiles as it is (:func:`kernels`), so that a compiled step loop
and the Python right-hand side run the same code. The formulas are not
repeated here: the kernel calls

* :func:`crank_slider.friction._friction_terms` (the Table 1 terms, written
  once for the numpy, scalar and compiled paths; compiled with the `math`
  functions as its ``xp``),
* :func:`crank_slider.gas.pchip_eval` (the one evaluation routine of
  :class:`~crank_slider.gas.GasPressureTable`; the built-in
  :class:`~crank_slider.gas.WiebeDieselPressure` is such a table),
* :func:`crank_slider.load.dyno_torque` and :func:`~crank_slider.load.step_fraction`
  (what :class:`~crank_slider.load.Dynamometer` and
  :class:`~crank_slider.load.LoadStep` compute).

Output layout (``out``, float64, length :data:`N_OUT`)
------------------------------------------------------
``out[OUT_P_GAS]`` pressure difference across the piston (gas minus
crankcase), Pa; ``out[OUT_T_LOAD]`` load torque, N m, positive resisting;
``out[OUT_F_PISTON]`` force along the piston joint, N (``-p_gas area +
ring_boundary + ring_viscous + skirt``); ``out[OUT_TORQUES + k]`` torque
about K at station ``STATIONS[k]`` (gear, journal1, journal2, flywheel,
pin), N m: ``valve_train, half, half, -t_load, 0`` with ``half =
(auxiliaries + loaded_bearings) / 2``; ``out[OUT_FRICTION + k]`` the friction
term ``FRICTION_TERMS[k]`` (forces N, torques N m, ``scale`` applied).

Constant layout (``consts``, float64, 1-D; slots ``C_*``)
---------------------------------------------------------
Piston area (m^2), crankcase pressure (Pa), gas flag, the gas table's wrap
origin and period (rad), friction flag, bore, journal diameter and crank
radius (m), the load (kind :data:`LOAD_CONSTANT` or :data:`LOAD_DYNAMOMETER`,
the constant in N m, the dynamometer's set speed rad/s, feed-forward N m,
kp N m s/rad, ki N m/rad, start time s and angle rad), the number of load
steps, the friction parameters in :data:`FRICTION_FIELDS` order (SI, as
:class:`~crank_slider.friction.FrictionParameters`), then
:data:`STEP_WIDTH` slots per load step, innermost first (``S_AT_CYCLE`` 1.0
for a step at an engine cycle, ``S_AT`` its time s or cycle, ``S_RISE`` s,
``S_STEP`` N m). ``gas_tab`` is :meth:`GasPressureTable.kernel_arrays`'s
table, shape (n + 1, 5): breakpoints (rad) and the cubic's coefficients.
"""

from __future__ import annotations

import dataclasses
import math
import types
from collections import namedtuple
from dataclasses import dataclass

import numpy as np

from . import _jit
from .friction import (
    _SCALAR_MATH,
    FrictionComponents,
    FrictionParameters,
    _float_maximum,
    _friction_terms,
    _inv_sqrt_speed,
    _step,
    _window,
)
from .gas import GasPressureTable, WiebeDieselPressure, pchip_eval
from .load import Dynamometer, LoadModel, LoadStep, dyno_integral, dyno_torque, step_fraction

__all__ = [
    "STATIONS", "FRICTION_TERMS", "FRICTION_FIELDS", "N_OUT", "OUT_P_GAS", "OUT_T_LOAD",
    "OUT_F_PISTON", "OUT_TORQUES", "OUT_FRICTION", "CompiledForcing", "ForcingNotCompilable",
    "applied_scalars", "applied_scalars_into", "piston_scalars", "assemble_forces",
    "force_powers", "plant_forces",
    "gas_scalar", "load_scalar", "compile_forcing", "plant_consts", "kernels", "kernel",
    "numba_available",
]

#: the stations where torques act, the order of ``out[OUT_TORQUES:OUT_TORQUES + 5]``
#: (also :data:`crank_slider.plant.STATIONS`)
STATIONS = ("gear", "journal1", "journal2", "flywheel", "pin")
#: the friction terms, the order of ``out[OUT_FRICTION:OUT_FRICTION + 6]``
FRICTION_TERMS = FrictionComponents._fields
#: the FrictionParameters fields, the order of their slots from C_FRICTION0
FRICTION_FIELDS = tuple(f.name for f in dataclasses.fields(FrictionParameters))

# ----------------------------------------------------------------- output slots
OUT_P_GAS = 0
OUT_T_LOAD = 1
OUT_F_PISTON = 2
OUT_TORQUES = 3
OUT_FRICTION = OUT_TORQUES + len(STATIONS)
N_OUT = OUT_FRICTION + len(FRICTION_TERMS)
_S_GEAR, _S_J1, _S_J2, _S_FLYWHEEL, _S_PIN = (OUT_TORQUES + k for k in range(len(STATIONS)))

# ---------------------------------------------------------------- const slots
C_AREA = 0            # piston area, m^2
C_PCC = 1             # crankcase pressure, Pa
C_GAS = 2             # 1.0: gas table in gas_tab; 0.0: no gas force
C_GAS_WRAP = 3        # wrap origin of the table, rad
C_GAS_PERIOD = 4      # period of its breakpoints, rad
C_FRICTION = 5        # 1.0: Table 1 friction; 0.0: none
C_BORE = 6            # m
C_JOURNAL = 7         # loaded journal diameter, m
C_CRANK_RADIUS = 8    # m
C_LOAD_KIND = 9       # LOAD_CONSTANT or LOAD_DYNAMOMETER (the base of any steps)
C_LOAD_CONST = 10     # N m
C_DYNO_OMEGA = 11     # set speed, rad/s
C_DYNO_T0_LOAD = 12   # feed-forward torque, N m
C_DYNO_KP = 13        # N m s/rad
C_DYNO_KI = 14        # N m/rad
C_DYNO_T0 = 15        # start of the integral, s
C_DYNO_THETA0 = 16    # start of the integral, rad
C_N_STEPS = 17        # number of load steps
C_FRICTION0 = 18      # FrictionParameters fields (FRICTION_FIELDS order)
C_STEPS0 = C_FRICTION0 + len(FRICTION_FIELDS)
N_CONSTS = C_STEPS0   # length without load steps
STEP_WIDTH = 4
S_AT_CYCLE, S_AT, S_RISE, S_STEP = range(STEP_WIDTH)

LOAD_CONSTANT = 0.0
LOAD_DYNAMOMETER = 1.0

# gas_tab columns
GT_X = 0
GT_COEF = 1

#: the FrictionParameters as the kernel reads them (Python floats, the fields' names)
FrictionFloats = namedtuple("FrictionFloats", FRICTION_FIELDS)


def _friction_params(consts):
    """The friction parameters of `consts` as a FrictionFloats (the kernels' ``p``)."""
    o = C_FRICTION0
    if len(FRICTION_FIELDS) != 13:  # pragma: no cover - a field added: extend the line below
        raise RuntimeError("FrictionParameters changed: update _friction_params")
    return FrictionFloats(consts[o], consts[o + 1], consts[o + 2], consts[o + 3], consts[o + 4],
                          consts[o + 5], consts[o + 6], consts[o + 7], consts[o + 8],
                          consts[o + 9], consts[o + 10], consts[o + 11], consts[o + 12])


def load_scalar(consts, t, theta, theta_dot):
    """Load torque in N m (positive resisting) at time t (s), rigid crank angle theta
    (rad) and speed theta_dot (rad/s): the base load plus each step, innermost first
    (the order in which nested :class:`LoadStep` objects add them)."""
    if consts[C_LOAD_KIND] == LOAD_DYNAMOMETER:
        t_load = dyno_torque(consts[C_DYNO_OMEGA], consts[C_DYNO_T0_LOAD], consts[C_DYNO_KP],
                             consts[C_DYNO_KI], consts[C_DYNO_T0], consts[C_DYNO_THETA0], t,
                             theta, theta_dot)
    else:
        t_load = consts[C_LOAD_CONST]
    for k in range(int(consts[C_N_STEPS])):
        o = C_STEPS0 + STEP_WIDTH * k
        frac = step_fraction(consts[o + S_AT_CYCLE] != 0.0, consts[o + S_AT],
                             consts[o + S_RISE], t, theta)
        t_load = t_load + consts[o + S_STEP] * frac
    return t_load


def gas_scalar(consts, gas_tab, ang_pin):
    """Pressure difference across the piston in Pa at throw angle ang_pin (rad)."""
    if consts[C_GAS] == 0.0:
        return 0.0
    n = gas_tab.shape[0]
    return pchip_eval(consts[C_GAS_WRAP], gas_tab[:, GT_X], consts[C_GAS_PERIOD],
                      gas_tab[:, GT_COEF:], n - 2, ang_pin, 0) - consts[C_PCC]


def piston_scalars(consts, p_gas, t_load, ang_pin, w_pin, v_piston, out):
    """``out`` (:data:`N_OUT`) for a given pressure difference and load; returns out.

    Parameters
    ----------
    consts : ndarray, shape (>= N_CONSTS,)
        :func:`plant_consts` or :attr:`CompiledForcing.consts` (only the
        area, friction flag, geometry and friction slots are read).
    p_gas : float
        Pressure difference across the piston, Pa.
    t_load : float
        Load torque at the flywheel, N m, positive resisting.
    ang_pin, w_pin : float
        Angle (rad, the gas model's throw angle) and angular rate (rad/s) of
        the crank pin station: the friction's theta and theta_dot.
    v_piston : float
        Piston velocity along I, m/s.
    out : ndarray, shape (N_OUT,)
    """
    if consts[C_FRICTION] != 0.0:
        p = _friction_params(consts)
        f_rm, f_rv, f_sk, t_vt, t_a, t_lb = _friction_terms(
            p, consts[C_BORE], consts[C_JOURNAL], consts[C_CRANK_RADIUS], ang_pin, w_pin,
            v_piston, p_gas, _KERNEL_MATH)
        k = p.scale
        f_rm = k * f_rm
        f_rv = k * f_rv
        f_sk = k * f_sk
        t_vt = k * t_vt
        t_a = k * t_a
        t_lb = k * t_lb
    else:
        f_rm = f_rv = f_sk = t_vt = t_a = t_lb = 0.0
    out[OUT_P_GAS] = p_gas
    out[OUT_T_LOAD] = t_load
    out[OUT_F_PISTON] = -p_gas * consts[C_AREA] + f_rm + f_rv + f_sk
    half = 0.5 * (t_a + t_lb)
    out[_S_GEAR] = t_vt
    out[_S_J1] = half
    out[_S_J2] = half
    out[_S_FLYWHEEL] = -t_load
    out[_S_PIN] = 0.0
    o = OUT_FRICTION
    out[o] = f_rm
    out[o + 1] = f_rv
    out[o + 2] = f_sk
    out[o + 3] = t_vt
    out[o + 4] = t_a
    out[o + 5] = t_lb
    return out


def applied_scalars(consts, gas_tab, t, ang_pin, w_pin, v_piston, theta, theta_dot, out):
    """The applied forces' scalars at one state into ``out``; returns out.

    Parameters
    ----------
    consts : ndarray, shape (n_consts,)
        :attr:`CompiledForcing.consts`.
    gas_tab : ndarray, shape (n + 1, 5)
        :attr:`CompiledForcing.gas_tab`.
    t : float
        Time, s (the load may read it).
    ang_pin : float
        Station angle of the crank pin, rad: the gas model's throw angle and
        the friction's theta.
    w_pin : float
        Angular rate of the crank pin, rad/s (the friction's theta_dot).
    v_piston : float
        Piston velocity along I, m/s.
    theta, theta_dot : float
        Rigid crank angle (rad) and speed (rad/s) the load reads
        (:meth:`CrankSlider.crank_projection`).
    out : ndarray, shape (N_OUT,)
        Written as the module docstring lays out.
    """
    applied_scalars_into(consts, gas_tab, t, ang_pin, w_pin, v_piston, theta, theta_dot, out)
    return out


def applied_scalars_into(consts, gas_tab, t, ang_pin, w_pin, v_piston, theta, theta_dot,
                         out):
    """:func:`applied_scalars` returning nothing: for a caller compiled without numba's
    reference counting (``_jit.without_refcounts``), which would never release the
    reference to ``out`` that a returned array carries."""
    p_gas = gas_scalar(consts, gas_tab, ang_pin)
    t_load = load_scalar(consts, t, theta, theta_dot)
    piston_scalars(consts, p_gas, t_load, ang_pin, w_pin, v_piston, out)


def assemble_forces(consts, scalars, q, v, jz, k_idx, k, c_mat, i_piston, tau, power):
    """Generalized forces and powers from the scalars: what ``plant.applied_forces`` returns.

    ``tau = springs + damping + jz^T torques`` with ``tau[i_piston] +=
    f_piston``; ``power`` the power of each force in W in the order of
    ``dynamics.WORK_NAMES`` (gas, load, the six friction terms, damping).

    Parameters
    ----------
    consts : ndarray
        Constant slots (the piston area is read).
    scalars : ndarray, shape (N_OUT,)
        :func:`applied_scalars` or :func:`piston_scalars` at this state.
    q, v : ndarray, shape (nv,)
        Joint positions (rad, m) and velocities (rad/s, m/s).
    jz : ndarray, shape (5, nv)
        Angular velocity about K of each station per joint velocity
        (:attr:`StationKinematics.jz`).
    k_idx : ndarray of int64, shape (nk,)
        Compliant joints; ``k`` (nk,) their stiffness, N m/rad or N/m.
    c_mat : ndarray, shape (nv, nv)
        Structural damping matrix, N m s/rad and N s/m (zeros if rigid).
    i_piston : int
        Index of the piston joint.
    tau : ndarray, shape (nv,)
        Written: N m and N, gravity excluded.
    power : ndarray, shape (9,)
        Written: W.
    """
    damping = -(c_mat @ v)
    tau[:] = damping
    tau[k_idx] = -k * q[k_idx] + tau[k_idx]
    tau += jz.T @ scalars[OUT_TORQUES:OUT_FRICTION]
    tau[i_piston] += scalars[OUT_F_PISTON]
    w = jz @ v
    force_powers(consts, scalars, v[i_piston], w, damping @ v, power)


def force_powers(consts, scalars, v_piston, w_st, p_damping, power):
    """The power of each applied force in W, in the order of ``dynamics.WORK_NAMES``.

    Parameters
    ----------
    consts : ndarray
        Constant slots (the piston area is read).
    scalars : ndarray, shape (N_OUT,)
        :func:`applied_scalars` at this state.
    v_piston : float
        Piston velocity along I, m/s.
    w_st : ndarray, shape (5,)
        Angular velocity about K of the stations (STATIONS order), rad/s.
    p_damping : float
        Power of the structural damping, W (``damping @ v``).
    power : ndarray, shape (9,)
        Written: gas, load, the six friction terms, damping.
    """
    o = OUT_FRICTION
    w_half = 0.5 * (w_st[_S_J1 - OUT_TORQUES] + w_st[_S_J2 - OUT_TORQUES])
    power[0] = -scalars[OUT_P_GAS] * consts[C_AREA] * v_piston
    power[1] = -scalars[OUT_T_LOAD] * w_st[_S_FLYWHEEL - OUT_TORQUES]
    power[2] = scalars[o] * v_piston
    power[3] = scalars[o + 1] * v_piston
    power[4] = scalars[o + 2] * v_piston
    power[5] = scalars[o + 3] * w_st[_S_GEAR - OUT_TORQUES]
    power[6] = scalars[o + 4] * w_half
    power[7] = scalars[o + 5] * w_half
    power[8] = p_damping


def plant_forces(consts, gas_tab, t, q, v, jz, angles, crank_idx, crank_w, k_idx, k, c_mat,
                 i_piston, scalars, tau, power):
    """One state's applied forces: :func:`applied_scalars` then :func:`assemble_forces`.

    The rigid crank angle and speed the load reads are ``crank_w @ q[crank_idx]``
    and ``crank_w @ v[crank_idx]`` (:meth:`CrankSlider.crank_projection`); the
    crank pin's angle and rate are ``angles[pin]`` and ``jz[pin] @ v``
    (:meth:`CrankSlider.station_kinematics`). Writes ``scalars`` (N_OUT,),
    ``tau`` (nv,) and ``power`` (9,); arguments as for those two kernels.
    """
    theta = crank_w @ q[crank_idx]
    theta_dot = crank_w @ v[crank_idx]
    w_pin = jz[_S_PIN - OUT_TORQUES] @ v
    applied_scalars(consts, gas_tab, t, angles[_S_PIN - OUT_TORQUES], w_pin, v[i_piston], theta,
                    theta_dot, scalars)
    assemble_forces(consts, scalars, q, v, jz, k_idx, k, c_mat, i_piston, tau, power)


# The functions compiled together; _friction_terms gets _KERNEL_MATH as its xp.
_KERNEL_FUNCTIONS = (_friction_terms, _window, _step, _inv_sqrt_speed, _float_maximum,
                     pchip_eval, dyno_integral, dyno_torque, step_fraction, _friction_params,
                     load_scalar, gas_scalar, piston_scalars, applied_scalars_into,
                     applied_scalars, force_powers, assemble_forces, plant_forces)
_INLINE = ("_step", "_window", "_inv_sqrt_speed", "_float_maximum", "dyno_integral",
           "dyno_torque", "step_fraction", "_friction_params")
# The pure-Python kernels' xp: the scalar path's (Python floats, numpy's tanh in
# the window steps); replaced by _numba_math() when compiled.
_KERNEL_MATH = _SCALAR_MATH
_COMPILED: dict | None = None
_NUMBA_ERROR: str | None = None


def _search_right(x, t):
    return np.searchsorted(x, t, side="right")


def _numba_math(compiled: dict) -> types.ModuleType:
    """The `xp` of the compiled friction kernel: libm's functions (numba's math).

    Differs from the scalar path only in the window steps' tanh (libm's
    against numpy's, at most an ulp, the cancelling tail of the window: see
    crank_slider.friction).
    """
    m = types.ModuleType("crank_slider._kernel_math")
    m.tanh = math.tanh
    m.exp = math.exp
    m.sqrt = math.sqrt
    m.sin = math.sin
    m.cos = math.cos
    m.maximum = compiled["_float_maximum"]
    m.round = round
    m.step_tanh = math.tanh
    return m


def kernels() -> dict | None:
    """The kernels compiled by numba, by name (``applied_scalars``,
    ``piston_scalars``, ``gas_scalar``, ``load_scalar``, ...), or None when numba
    cannot be imported (use the module's Python functions, same results).
    Compiled lazily once per process (numba's disk cache makes later processes
    load them)."""
    global _COMPILED, _NUMBA_ERROR
    if _COMPILED is None and _NUMBA_ERROR is None:
        try:
            from ._numba_cache import import_numba

            numba = import_numba()
        except ImportError as exc:
            _NUMBA_ERROR = str(exc)
            return None

        search = numba.njit(cache=True, nogil=True, inline="always")(_search_right)
        maximum = numba.njit(cache=True, nogil=True, inline="always")(_float_maximum)
        xp = _numba_math({"_float_maximum": maximum})
        out = _jit.compile_functions(
            [f for f in _KERNEL_FUNCTIONS if f is not _float_maximum],
            overrides={"_right_index": search, "_KERNEL_MATH": xp, "_float_maximum": maximum},
            inline=_INLINE)
        if out is None:  # pragma: no cover - numba imported above
            _NUMBA_ERROR = "numba could not be imported"
            return None
        _COMPILED = out
    return _COMPILED


def numba_available() -> bool:
    """Whether the kernels run compiled (numba importable)."""
    return kernels() is not None


def kernel(name: str):
    """The named kernel: compiled when numba is there, else the Python function."""
    k = kernels()
    return k[name] if k is not None else globals()[name]


# ------------------------------------------------------------------ packing
class ForcingNotCompilable(TypeError):
    """:func:`compile_forcing` cannot pack this forcing (e.g. a Python callable).

    ``reason`` says which part and why; the caller runs the Python path
    (``Forcing.pressure``, ``Forcing.load_torque``, ``plant.applied_forces``).
    """

    def __init__(self, reason: str) -> None:
        super().__init__(reason)
        self.reason = reason


@dataclass(frozen=True, eq=False)
class CompiledForcing:
    """A :class:`~crank_slider.dynamics.Forcing` packed for :func:`applied_scalars`.

    Attributes
    ----------
    consts : ndarray, shape (n_consts,), float64, read-only
        The constant slots (module docstring).
    gas_tab : ndarray, shape (n + 1, 5), float64, read-only
        The gas table (one row of zeros when there is no gas force).
    description : str
        What was packed (gas model, load kind, friction on/off).
    """

    consts: np.ndarray
    gas_tab: np.ndarray
    description: str

    def scalars(self, t: float, ang_pin: float, w_pin: float, v_piston: float, theta: float,
                theta_dot: float, out: np.ndarray | None = None) -> np.ndarray:
        """:func:`applied_scalars` at one state (compiled if numba is there), shape (N_OUT,)."""
        if out is None:
            out = np.empty(N_OUT)
        return kernel("applied_scalars")(self.consts, self.gas_tab, t, ang_pin, w_pin,
                                         v_piston, theta, theta_dot, out)


_NO_GAS_TAB = np.zeros((2, 5))
_NO_GAS_TAB.setflags(write=False)


def _table_of(gas) -> GasPressureTable | None:
    """The GasPressureTable a gas model evaluates through, or None if it is not one."""
    if type(gas) is WiebeDieselPressure:
        return gas.table
    if isinstance(gas, GasPressureTable) and (
            type(gas).__call__ is GasPressureTable.__call__
            and type(gas)._scalar_eval is GasPressureTable._scalar_eval):
        return gas
    return None


def _friction_floats(params: FrictionParameters) -> list[float]:
    fields = getattr(params, "_scalar", None)
    if fields is None:
        raise ForcingNotCompilable(
            "friction parameters hold numpy floats other than float64 (the Python path "
            "computes some products in their precision)")
    return [getattr(fields, name) for name in FRICTION_FIELDS]


def plant_consts(params, *, friction: bool = True, area: float | None = None) -> np.ndarray:
    """The constant slots of an engine without gas or load (for :func:`piston_scalars`).

    Parameters
    ----------
    params : EngineParameters
    friction : bool
        Friction flag (the friction slots are packed only when it is set).
    area : float, optional
        Piston area in m^2 (default ``params.piston_area``).
    """
    c = np.zeros(N_CONSTS)
    c[C_AREA] = params.piston_area if area is None else area
    c[C_PCC] = params.crankcase_pressure
    c[C_FRICTION] = 1.0 if friction else 0.0
    c[C_BORE] = params.bore
    c[C_JOURNAL] = params.journal_diameter
    c[C_CRANK_RADIUS] = params.crank_radius
    if friction:
        c[C_FRICTION0:C_STEPS0] = _friction_floats(params.friction)
    c[C_LOAD_KIND] = LOAD_CONSTANT
    return c


def _pack_load(load, c: np.ndarray) -> tuple[list[list[float]], str]:
    """Fill the base-load slots of `c`; returns the steps (innermost first) and a label."""
    steps: list[list[float]] = []
    label = []
    while isinstance(load, LoadStep) and type(load).torque is LoadStep.torque \
            and type(load).fraction is LoadStep.fraction:
        if load.at_cycle is not None:
            steps.append([1.0, float(load.at_cycle), 0.0, float(load.step)])
        else:
            steps.append([0.0, float(load.at_time), float(load.rise_time), float(load.step)])
        label.append("step")
        load = load.base
    steps.reverse()
    if isinstance(load, Dynamometer) and type(load).torque is Dynamometer.torque:
        c[C_LOAD_KIND] = LOAD_DYNAMOMETER
        c[C_DYNO_OMEGA] = load.omega_set
        c[C_DYNO_T0_LOAD] = load.t0_load
        c[C_DYNO_KP] = load.kp
        c[C_DYNO_KI] = load.ki
        c[C_DYNO_T0] = 0.0 if load.t0 is None else load.t0
        c[C_DYNO_THETA0] = 0.0 if load.theta0 is None else load.theta0
        base = "dynamometer"
    elif isinstance(load, LoadModel):
        raise ForcingNotCompilable(f"load model {type(load).__name__} has no compiled kernel "
                                   "(Dynamometer, LoadStep and constants have)")
    elif callable(load):
        raise ForcingNotCompilable("load is a Python callable (a function of time): not "
                                   "compilable")
    else:
        try:
            value = float(load)
        except (TypeError, ValueError):
            raise ForcingNotCompilable(f"load {load!r} is not a number, callable or "
                                       "LoadModel") from None
        c[C_LOAD_KIND] = LOAD_CONSTANT
        c[C_LOAD_CONST] = value
        base = "constant"
    return steps, " + ".join([base] + label)


def compile_forcing(plant, forcing) -> CompiledForcing:
    """Pack a plant's forcing for the compiled kernels.

    Parameters
    ----------
    plant : CrankSlider
        Gives the engine (geometry, piston area, friction parameters).
    forcing : Forcing
        Gas None, a :class:`~crank_slider.gas.GasPressureTable` or
        :class:`~crank_slider.gas.WiebeDieselPressure` (what ``simulate``'s
        ``gas="default"`` and ``"motored"`` give); load a constant,
        :class:`~crank_slider.load.Dynamometer` or
        :class:`~crank_slider.load.LoadStep` (nested, over a constant or a
        dynamometer); friction on or off. A load model as the run started it
        (:meth:`~crank_slider.load.LoadModel.started`): an unset start counts
        as t0 = 0 s, theta0 = 0 rad, as the Python model does.

    Returns
    -------
    CompiledForcing

    Raises
    ------
    ForcingNotCompilable
        (a TypeError) for anything else: a user gas model or load function
        (Python callables), a LoadModel subclass of the user's; ``reason``
        says which.
    """
    params = plant.params
    c = plant_consts(params, friction=bool(forcing.friction), area=plant._area)
    c[C_PCC] = float(forcing.crankcase_pressure)
    gas = forcing.gas
    if gas is None:
        tab = _NO_GAS_TAB
        gas_label = "no gas"
    else:
        table = _table_of(gas)
        if table is None:
            raise ForcingNotCompilable(f"gas model {type(gas).__name__} is a Python callable: "
                                       "only GasPressureTable and WiebeDieselPressure compile")
        wrap, period, tab = table.kernel_arrays()
        c[C_GAS] = 1.0
        c[C_GAS_WRAP] = wrap
        c[C_GAS_PERIOD] = period
        tab.setflags(write=False)
        gas_label = type(gas).__name__
    steps, load_label = _pack_load(forcing.load, c)
    c[C_N_STEPS] = len(steps)
    if steps:
        c = np.concatenate([c, np.asarray(steps, dtype=float).ravel()])
    c = np.ascontiguousarray(c)
    c.setflags(write=False)
    desc = (f"gas {gas_label}, load {load_label}, "
            f"friction {'on' if forcing.friction else 'off'}")
    return CompiledForcing(c, tab, desc)
