"""Thin adapter over Pinocchio 4.1: every camelCase call of the toolkit lives here.

A Pinocchio upgrade should touch this file only. Names are PEP 8; arguments
are the Pinocchio objects themselves, so a Pinocchio user can mix these with
any Pinocchio algorithm on the same model.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

__all__ = [
    "pin",
    "LOCAL",
    "WORLD",
    "LOCAL_WORLD_ALIGNED",
    "model_from_urdf_string",
    "geometry_from_urdf_string",
    "point_closure",
    "constraint_vectors",
    "constraint_datas",
    "init_constraint_dynamics",
    "proximal_settings",
    "constraint_dynamics",
    "constraint_cholesky_inverse",
    "closure_state_from_constraint_datas",
    "closure_residual_from_constraint_datas",
    "kinetic_energy_from_factorised",
    "potential_energy_from_data",
    "forward_kinematics",
    "update_frames",
    "frame_placement",
    "frame_jacobian",
    "mass_matrix",
    "mass_matrix_fast",
    "nonlinear_effects",
    "potential_energy",
    "kinetic_energy",
    "constraint_jacobian",
    "joint_id",
    "frame_id",
    "se3",
]

LOCAL = pin.ReferenceFrame.LOCAL
WORLD = pin.ReferenceFrame.WORLD
LOCAL_WORLD_ALIGNED = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED


def model_from_urdf_string(text: str) -> pin.Model:
    return pin.buildModelFromXML(text)


def geometry_from_urdf_string(model: pin.Model, text: str) -> pin.GeometryModel:
    return pin.buildGeomFromUrdfString(model, text, pin.GeometryType.VISUAL)


def se3(rotation: np.ndarray | None = None, translation=None) -> pin.SE3:
    rot = np.eye(3) if rotation is None else np.asarray(rotation, dtype=float)
    t = np.zeros(3) if translation is None else np.asarray(translation, dtype=float)
    return pin.SE3(rot, t)


def joint_id(model: pin.Model, name: str) -> int:
    if not model.existJointName(name):
        raise KeyError(f"no joint named {name!r} in the model")
    return int(model.getJointId(name))


def frame_id(model: pin.Model, name: str) -> int:
    """Id of the body frame (URDF link) named ``name``."""
    if not model.existFrame(name, pin.FrameType.BODY):
        raise KeyError(f"no body frame named {name!r} in the model")
    return int(model.getFrameId(name, pin.FrameType.BODY))


def point_closure(model: pin.Model, name: str, joint1: int, placement1: pin.SE3,
                  joint2: int, placement2: pin.SE3, kp: float, kd: float
                  ) -> pin.RigidConstraintModel:
    """A 3-D point closure (RigidConstraintModel CONTACT_3D) in joint 1's contact frame.

    Baumgarte gains kp (1/s^2) and kd (1/s) drive the position and velocity
    errors back to zero.
    """
    cm = pin.RigidConstraintModel(pin.ContactType.CONTACT_3D, model, joint1, placement1,
                                  joint2, placement2, LOCAL)
    cm.name = name
    cm.setBaumgarteCorrectorParameters(pin.BaumgarteCorrectorParameters(kp, kd))
    return cm


def constraint_vectors(cmodels: list[pin.RigidConstraintModel]):
    """StdVec of constraint models and of their datas.

    The StdVec holds copies: options must be set before, or on the element
    inside the vector (CONVENTIONS.md).
    """
    vm = pin.StdVec_RigidConstraintModel()
    for cm in cmodels:
        vm.append(cm)
    vd = pin.StdVec_RigidConstraintData()
    for cm in vm:
        vd.append(cm.createData())
    return vm, vd


def constraint_datas(cmodels):
    """A StdVec of fresh datas for a StdVec of constraint models."""
    vd = pin.StdVec_RigidConstraintData()
    for cm in cmodels:
        vd.append(cm.createData())
    return vd


def init_constraint_dynamics(model, data, cmodels, cdatas) -> None:
    pin.initConstraintDynamics(model, data, cmodels, cdatas)


def proximal_settings(accuracy: float, mu: float, max_iter: int) -> pin.ProximalSettings:
    """Proximal solver settings (absolute and relative accuracy, mu, iterations)."""
    return pin.ProximalSettings(accuracy, accuracy, mu, max_iter)


def constraint_dynamics(model, data, q, v, tau, cmodels, cdatas, prox) -> np.ndarray:
    """Constrained forward dynamics; forces in ``data.lambda_c``."""
    return pin.constraintDynamics(model, data, q, v, tau, cmodels, cdatas, prox)


def constraint_cholesky_inverse(data) -> np.ndarray:
    """Inverse of the KKT matrix [[-(mu I), J], [J^T, M]] factorised by the last
    :func:`constraint_dynamics` (``data.constraint_chol``), constraint rows
    first: shape (nc + nv, nc + nv); its (nv, nv) block is the constrained
    inverse mass matrix."""
    return np.asarray(data.constraint_chol.inverse())


def closure_state_from_constraint_datas(model, data, cmodels, cdatas
                                        ) -> tuple[np.ndarray, np.ndarray]:
    """(position errors (rows,) in m, Jacobian (rows, nv)) of the closures, read from
    the constraint datas that the last :func:`constraint_dynamics` computed.

    The errors are each closure's ``c1Mc2`` translation (the second point
    relative to the first, in the first point's frame); Pinocchio's
    constraint Jacobian is the derivative of the first point relative to the
    second, so it is negated here: the same rows as the plant's
    ``closure_jacobian`` (checked to 1e-15 in tests/test_fullspeed.py).
    """
    res = np.concatenate([np.asarray(cd.c1Mc2.translation) for cd in cdatas])
    jac = -np.asarray(pin.getConstraintsJacobian(model, data, cmodels, cdatas))
    return res, jac


def closure_residual_from_constraint_datas(cdatas) -> np.ndarray:
    """Position errors (rows,) in m of the closures at the q of the last
    :func:`constraint_dynamics` (as in :func:`closure_state_from_constraint_datas`)."""
    return np.concatenate([np.asarray(cd.c1Mc2.translation) for cd in cdatas])


def kinetic_energy_from_factorised(data, v) -> float:
    """v^T M v / 2 in J with the mass matrix the last :func:`constraint_dynamics`
    computed (``data.M``; only its upper triangle is the matrix: the lower one
    holds stale values), summed over the upper triangle by a compiled loop."""
    from ._kinematics import upper_half_quadratic_form

    return upper_half_quadratic_form(np.asarray(data.M), v)


def potential_energy_from_data(model, data) -> float:
    """Gravity potential energy in J from the joint placements already in ``data``
    (after :func:`constraint_dynamics` or :func:`forward_kinematics`)."""
    return float(pin.computePotentialEnergy(model, data))


def forward_kinematics(model, data, q, v=None, a=None) -> None:
    if v is None:
        pin.forwardKinematics(model, data, q)
    elif a is None:
        pin.forwardKinematics(model, data, q, v)
    else:
        pin.forwardKinematics(model, data, q, v, a)


def update_frames(model, data) -> None:
    pin.updateFramePlacements(model, data)


def frame_placement(model, data, fid: int) -> pin.SE3:
    return data.oMf[fid]


def frame_jacobian(model, data, q, fid: int, ref=LOCAL_WORLD_ALIGNED) -> np.ndarray:
    return pin.computeFrameJacobian(model, data, q, fid, ref)


def joint_jacobians(model, data, q) -> None:
    """Kinematics and all joint Jacobians at q (for repeated frame_jacobian_cached)."""
    pin.computeJointJacobians(model, data, q)
    pin.updateFramePlacements(model, data)


def joint_jacobians_world(data) -> np.ndarray:
    """The stacked joint Jacobians (6, nv) in world axes of the last :func:`joint_jacobians`
    (linear rows 0-2, angular rows 3-5)."""
    return np.asarray(data.J)


def frame_jacobian_cached(model, data, fid: int, ref=LOCAL_WORLD_ALIGNED) -> np.ndarray:
    """Frame Jacobian from the joint Jacobians of the last :func:`joint_jacobians`."""
    return pin.getFrameJacobian(model, data, fid, ref)


def frame_classical_acceleration(model, data, fid: int) -> np.ndarray:
    """Classical linear acceleration (3,) of a frame's origin in world axes,
    after forward_kinematics(q, v, a) (updates the frame placement too)."""
    pin.updateFramePlacement(model, data, fid)
    return np.array(pin.getFrameClassicalAcceleration(model, data, fid,
                                                       LOCAL_WORLD_ALIGNED).linear)


def frame_acceleration(model, data, fid: int, ref=LOCAL_WORLD_ALIGNED):
    """Spatial acceleration of a frame after forward_kinematics(q, v, a).

    Its angular part is the time derivative of the angular velocity (exact
    for angular motion; the linear part is the spatial, not classical, one).
    """
    return pin.getFrameAcceleration(model, data, fid, ref)


def mass_matrix(model, data, q) -> np.ndarray:
    """Full symmetric joint-space mass matrix (crba fills only the upper triangle)."""
    m = pin.crba(model, data, q)
    return np.triu(m) + np.triu(m, 1).T


_CRBA_SYMMETRIC: bool | None = None


def mass_matrix_fast(model, data, q) -> np.ndarray:
    """:func:`mass_matrix` without the symmetrising copy where the binding returns the
    full matrix (pin 4.1's Python ``crba`` does; the C++ fills the upper
    triangle). Checked on the first call of the process (against the upper
    triangle mirrored, exactly); if it is not symmetric, mirrored every call."""
    global _CRBA_SYMMETRIC
    m = pin.crba(model, data, q)
    if _CRBA_SYMMETRIC is None:
        _CRBA_SYMMETRIC = bool(np.array_equal(m, np.triu(m) + np.triu(m, 1).T))
    if _CRBA_SYMMETRIC:
        return m
    return np.triu(m) + np.triu(m, 1).T


def nonlinear_effects(model, data, q, v) -> np.ndarray:
    return pin.nonLinearEffects(model, data, q, v)


def potential_energy(model, data, q) -> float:
    return float(pin.computePotentialEnergy(model, data, q))


def kinetic_energy(model, data, q, v) -> float:
    return float(pin.computeKineticEnergy(model, data, q, v))


def constraint_jacobian(model, data, q, cmodels, cdatas) -> np.ndarray:
    """Stacked constraint Jacobian, shape (rows, nv), at configuration q.

    Runs the kinematics and each constraint's ``calc`` first: Pinocchio reads
    whatever constraint data it finds (CONVENTIONS.md).
    """
    pin.forwardKinematics(model, data, q)
    pin.computeJointJacobians(model, data, q)
    for cm, cd in zip(cmodels, cdatas, strict=True):
        cm.calc(model, data, cd)
    return pin.getConstraintsJacobian(model, data, cmodels, cdatas)
