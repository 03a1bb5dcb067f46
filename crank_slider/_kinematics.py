"""The sensor stations' kinematics of the elastic plant, compiled (numba).

:meth:`CrankSlider.station_kinematics` runs Pinocchio's
``computeJointJacobians`` and ``updateFramePlacements`` over all 53 joints
and 120 frames and then reads five frame placements through the Python
binding (each read of ``data.oMf[i].rotation`` is a copy, ~3-9 us on the
project's machines). The right-hand side needs only the stations' rotations
about K and their angular-velocity rows, which depend on the rotations along
the crankshaft chain alone. :class:`StationChain` holds that chain (each
joint's parent, placement rotation, axis, q/v index: read once from the
Pinocchio model) and :meth:`StationChain.evaluate` composes the rotations in
a compiled loop: the same numbers as the Pinocchio pass to round-off
(``tests/test_fullspeed.py`` checks them against Pinocchio's frame
Jacobians), without touching ``data``.

Where numba is missing, :func:`compiled_kernel` returns None and the plant
keeps the Pinocchio pass.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["StationChain", "compiled_kernel", "upper_half_quadratic_form"]


def _stations_kernel(q, v, a, ints, floats, out):
    """Fill ``out`` with jz (ns, nv), the angles (ns,) and, if ``v`` and ``a`` are not
    empty, the stations' angular accelerations about K (ns,), rad/s^2.

    The tables come packed (a numba call pays per argument): ``ints`` =
    (n, ns, nv, root index, parent (n), revolute (n), idx_q (n), idx_v (n),
    station joint (ns)); ``floats`` = (placement rotations (n, 3, 3), axes
    (n, 3), station frame rotations (ns, 3, 3), support (ns, nv)); ``out`` =
    (jz, angles, accelerations (ns), scratch rotations (n, 3, 3), scratch wz
    (nv), scratch angular velocities (n, 3), scratch acceleration terms (nv)), so that calls
    on one chain from several threads do not share scratch space. Rotations
    compose parent-first
    (Pinocchio orders joints so that a parent precedes its children).
    """
    n, ns, nv, root_idx = ints[0], ints[1], ints[2], ints[3]
    parent = ints[4:4 + n]
    revolute = ints[4 + n:4 + 2 * n]
    idx_q = ints[4 + 2 * n:4 + 3 * n]
    idx_v = ints[4 + 3 * n:4 + 4 * n]
    st_joint = ints[4 + 4 * n:4 + 4 * n + ns]
    o = 0
    rp = floats[o:o + 9 * n].reshape((n, 3, 3))
    o += 9 * n
    axis = floats[o:o + 3 * n].reshape((n, 3))
    o += 3 * n
    rf = floats[o:o + 9 * ns].reshape((ns, 3, 3))
    o += 9 * ns
    support = floats[o:o + ns * nv].reshape((ns, nv))
    jz_out = out[:ns * nv].reshape((ns, nv))
    ang_out = out[ns * nv:ns * nv + ns]
    acc_out = out[ns * nv + ns:ns * nv + 2 * ns]
    o = ns * nv + 2 * ns
    rot = out[o:o + 9 * n].reshape((n, 3, 3))
    o += 9 * n
    wz = out[o:o + nv]
    o += nv
    omega = out[o:o + 3 * n].reshape((n, 3))
    o += 3 * n
    cterm = out[o:o + nv]
    motion = v.shape[0] > 0
    for i in range(nv):
        wz[i] = 0.0
        cterm[i] = 0.0
    for i in range(n):
        pj = parent[i]
        # P = R_parent @ Rp (world rotation of the joint's placement frame)
        p00 = p01 = p02 = p10 = p11 = p12 = p20 = p21 = p22 = 0.0
        if pj < 0:
            p00, p01, p02 = rp[i, 0, 0], rp[i, 0, 1], rp[i, 0, 2]
            p10, p11, p12 = rp[i, 1, 0], rp[i, 1, 1], rp[i, 1, 2]
            p20, p21, p22 = rp[i, 2, 0], rp[i, 2, 1], rp[i, 2, 2]
        else:
            ra = rot[pj]
            rb = rp[i]
            p00 = ra[0, 0] * rb[0, 0] + ra[0, 1] * rb[1, 0] + ra[0, 2] * rb[2, 0]
            p01 = ra[0, 0] * rb[0, 1] + ra[0, 1] * rb[1, 1] + ra[0, 2] * rb[2, 1]
            p02 = ra[0, 0] * rb[0, 2] + ra[0, 1] * rb[1, 2] + ra[0, 2] * rb[2, 2]
            p10 = ra[1, 0] * rb[0, 0] + ra[1, 1] * rb[1, 0] + ra[1, 2] * rb[2, 0]
            p11 = ra[1, 0] * rb[0, 1] + ra[1, 1] * rb[1, 1] + ra[1, 2] * rb[2, 1]
            p12 = ra[1, 0] * rb[0, 2] + ra[1, 1] * rb[1, 2] + ra[1, 2] * rb[2, 2]
            p20 = ra[2, 0] * rb[0, 0] + ra[2, 1] * rb[1, 0] + ra[2, 2] * rb[2, 0]
            p21 = ra[2, 0] * rb[0, 1] + ra[2, 1] * rb[1, 1] + ra[2, 2] * rb[2, 1]
            p22 = ra[2, 0] * rb[0, 2] + ra[2, 1] * rb[1, 2] + ra[2, 2] * rb[2, 2]
        if revolute[i]:
            ux, uy, uz = axis[i, 0], axis[i, 1], axis[i, 2]
            th = q[idx_q[i]]
            c = math.cos(th)
            s = math.sin(th)
            t = 1.0 - c
            # Rodrigues: c I + s [u]x + t u u^T
            r00 = c + t * ux * ux
            r01 = t * ux * uy - s * uz
            r02 = t * ux * uz + s * uy
            r10 = t * ux * uy + s * uz
            r11 = c + t * uy * uy
            r12 = t * uy * uz - s * ux
            r20 = t * ux * uz - s * uy
            r21 = t * uy * uz + s * ux
            r22 = c + t * uz * uz
            o = rot[i]
            o[0, 0] = p00 * r00 + p01 * r10 + p02 * r20
            o[0, 1] = p00 * r01 + p01 * r11 + p02 * r21
            o[0, 2] = p00 * r02 + p01 * r12 + p02 * r22
            o[1, 0] = p10 * r00 + p11 * r10 + p12 * r20
            o[1, 1] = p10 * r01 + p11 * r11 + p12 * r21
            o[1, 2] = p10 * r02 + p11 * r12 + p12 * r22
            o[2, 0] = p20 * r00 + p21 * r10 + p22 * r20
            o[2, 1] = p20 * r01 + p21 * r11 + p22 * r21
            o[2, 2] = p20 * r02 + p21 * r12 + p22 * r22
            # angular velocity per unit joint rate in world axes: w = P u
            # (the joint's own rotation leaves its axis fixed); its K component
            wx = p00 * ux + p01 * uy + p02 * uz
            wy = p10 * ux + p11 * uy + p12 * uz
            wzz = p20 * ux + p21 * uy + p22 * uz
            wz[idx_v[i]] = wzz
            if motion:
                # body angular velocity: the parent's plus w v_j; the rate of
                # w is (parent's angular velocity) x w, so the joint's share of
                # a station's angular acceleration about K is
                # w_z a_j + ((omega_parent x w)_z) v_j
                ox = oy = oz = 0.0
                if pj >= 0:
                    ox, oy, oz = omega[pj, 0], omega[pj, 1], omega[pj, 2]
                vj = v[idx_v[i]]
                omega[i, 0] = ox + wx * vj
                omega[i, 1] = oy + wy * vj
                omega[i, 2] = oz + wzz * vj
                cterm[idx_v[i]] = wzz * a[idx_v[i]] + (ox * wy - oy * wx) * vj
        else:
            o = rot[i]
            o[0, 0], o[0, 1], o[0, 2] = p00, p01, p02
            o[1, 0], o[1, 1], o[1, 2] = p10, p11, p12
            o[2, 0], o[2, 1], o[2, 2] = p20, p21, p22
            if motion:
                if pj >= 0:
                    omega[i, 0], omega[i, 1], omega[i, 2] = (omega[pj, 0], omega[pj, 1],
                                                             omega[pj, 2])
                else:
                    omega[i, 0] = omega[i, 1] = omega[i, 2] = 0.0
    for k in range(ns):
        acc = 0.0
        for j in range(nv):
            jz_out[k, j] = wz[j] * support[k, j]
            acc += cterm[j] * support[k, j]
        acc_out[k] = acc
    root = q[root_idx]
    c = math.cos(root)
    s = math.sin(root)
    for k in range(ns):
        ra = rot[st_joint[k]]
        rb = rf[k]
        # first column of the station frame's world rotation R_joint @ Rf
        x0 = ra[0, 0] * rb[0, 0] + ra[0, 1] * rb[1, 0] + ra[0, 2] * rb[2, 0]
        x1 = ra[1, 0] * rb[0, 0] + ra[1, 1] * rb[1, 0] + ra[1, 2] * rb[2, 0]
        # rotation about K relative to the root: (Rz(root)^T R) [1, 0], [0, 0]
        ang_out[k] = root + math.atan2(-s * x0 + c * x1, c * x0 + s * x1)


def _upper_quadratic_kernel(m, v):
    """v^T S v / 2 with S the symmetric matrix whose upper triangle is m's."""
    n = v.shape[0]
    acc = 0.0
    for i in range(n):
        row = 0.5 * m[i, i] * v[i]
        for j in range(i + 1, n):
            row += m[i, j] * v[j]
        acc += row * v[i]
    return acc


_COMPILED = None
_COMPILED_QF = None
_TRIED = False


def upper_half_quadratic_form(m: np.ndarray, v: np.ndarray) -> float:
    """v^T S v / 2 (e.g. a kinetic energy in J) with S the symmetric matrix whose upper
    triangle (diagonal included) is that of ``m`` (n, n); its lower triangle is
    not read. Compiled where numba is importable."""
    compiled_kernel()
    fn = _COMPILED_QF or _upper_quadratic_kernel
    return float(fn(np.ascontiguousarray(m, dtype=np.float64), _c(v)))


def compiled_kernel():
    """The numba-compiled kernel (compiled once per process, cached on disk), or None
    where numba is not importable."""
    global _COMPILED, _TRIED
    if not _TRIED:
        _TRIED = True
        try:
            from ._numba_cache import import_numba

            numba = import_numba()
        except ImportError:  # pragma: no cover - numba is a dependency
            return None
        _COMPILED = numba.njit(cache=True, nogil=True)(_stations_kernel)
        global _COMPILED_QF
        _COMPILED_QF = numba.njit(cache=True, nogil=True)(_upper_quadratic_kernel)
    return _COMPILED


class StationChain:
    """The crankshaft chain that carries the sensor stations, as flat arrays.

    Parameters
    ----------
    model : pinocchio.Model
        The elastic plant's model (revolute joints about x, y, z or an
        unaligned axis; prismatic joints; each with nq = nv = 1).
    station_frames : sequence of int
        Frame ids of the stations, in the order of ``plant.STATIONS``.
    support : ndarray, shape (n_stations, nv)
        1 where a joint velocity moves the station's body.
    root_index : int
        Index in q of the crank joint (the root of the chain).
    """

    def __init__(self, model, station_frames, support: np.ndarray, root_index: int) -> None:
        joints = set()
        for fid in station_frames:
            joints.update(j for j in model.supports[model.frames[fid].parentJoint] if j > 0)
        chain = sorted(joints)
        pos = {j: k for k, j in enumerate(chain)}
        n = len(chain)
        self.parent = np.full(n, -1, dtype=np.int64)
        self.rp = np.zeros((n, 3, 3))
        self.axis = np.zeros((n, 3))
        self.revolute = np.zeros(n, dtype=np.bool_)
        self.idx_q = np.zeros(n, dtype=np.int64)
        self.idx_v = np.zeros(n, dtype=np.int64)
        axes = {"RX": (1.0, 0.0, 0.0), "RY": (0.0, 1.0, 0.0), "RZ": (0.0, 0.0, 1.0)}
        for k, j in enumerate(chain):
            par = int(model.parents[j])
            if par > 0 and par not in pos:  # pragma: no cover - supports are closed chains
                raise RuntimeError(f"joint {model.names[j]}'s parent is not in the chain")
            self.parent[k] = pos.get(par, -1)
            self.rp[k] = model.jointPlacements[j].rotation
            jm = model.joints[j]
            if jm.nq != 1 or jm.nv != 1:  # pragma: no cover - the URDF has 1-DOF joints only
                raise RuntimeError(f"joint {model.names[j]} is not a 1-DOF joint")
            self.idx_q[k], self.idx_v[k] = jm.idx_q, jm.idx_v
            short = jm.shortname()
            if short == "JointModelRevoluteUnaligned":
                self.revolute[k] = True
                self.axis[k] = np.asarray(jm.extract().axis, dtype=float)
            elif short[-2:] in axes and short.startswith("JointModelR"):
                self.revolute[k] = True
                self.axis[k] = axes[short[-2:]]
            elif short.startswith("JointModelP"):
                self.revolute[k] = False
            else:  # pragma: no cover - no other joint type in the URDF
                raise RuntimeError(f"unsupported joint type {short} ({model.names[j]})")
        self.st_joint = np.array([pos[model.frames[f].parentJoint] for f in station_frames],
                                 dtype=np.int64)
        self.rf = np.array([model.frames[f].placement.rotation for f in station_frames])
        self.support = np.ascontiguousarray(support, dtype=float)
        self.root_index = int(root_index)
        self.nv = int(model.nv)
        ns = self.st_joint.size
        self._ints = np.concatenate([[n, ns, self.nv, self.root_index], self.parent,
                                     self.revolute.astype(np.int64), self.idx_q, self.idx_v,
                                     self.st_joint]).astype(np.int64)
        self._floats = np.concatenate([self.rp.ravel(), self.axis.ravel(), self.rf.ravel(),
                                       self.support.ravel()])
        self._out_size = ns * self.nv + 2 * ns + 9 * n + 2 * self.nv + 3 * n
        self._empty = np.zeros(0)

    def evaluate(self, q: np.ndarray, kernel=None) -> tuple[np.ndarray, np.ndarray]:
        """(jz, angles) at joint positions ``q``: jz (n_stations, nv) the stations'
        angular velocity about K per unit joint velocity (rad/s per rad/s or
        per m/s), angles (n_stations,) their rotation about K in rad
        (cumulative, as the root joint's angle).

        ``kernel``: the function to run (default the compiled one; the
        pure-Python ``_stations_kernel`` gives the same numbers).
        """
        kernel = kernel or compiled_kernel() or _stations_kernel
        ns, nv = self.st_joint.size, self.nv
        out = np.empty(self._out_size)
        e = self._empty
        kernel(_c(q), e, e, self._ints, self._floats, out)
        return out[:ns * nv].reshape(ns, nv), out[ns * nv:ns * nv + ns]

    def evaluate_motion(self, q: np.ndarray, v: np.ndarray, a: np.ndarray, kernel=None
                        ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(jz, angles, accelerations) at the state (q, v) with joint accelerations
        ``a`` (nv,): as :meth:`evaluate`, plus each station's angular
        acceleration about K in rad/s^2 (sum over its supporting joints of
        w_z a_j + (omega_parent x w)_z v_j, w the joint's world axis)."""
        kernel = kernel or compiled_kernel() or _stations_kernel
        ns, nv = self.st_joint.size, self.nv
        out = np.empty(self._out_size)
        kernel(_c(q), _c(v), _c(a), self._ints, self._floats, out)
        return (out[:ns * nv].reshape(ns, nv), out[ns * nv:ns * nv + ns],
                out[ns * nv + ns:ns * nv + 2 * ns])


def _c(x: np.ndarray) -> np.ndarray:
    """x as a C-contiguous float64 array (itself when it already is one)."""
    if isinstance(x, np.ndarray) and x.dtype == np.float64 and x.flags.c_contiguous:
        return x
    return np.ascontiguousarray(x, dtype=np.float64)
