"""Attitude conversions, each named by its direction (from what, to what).

Direction cosines C turn body components into inertial ones (v = C v'); 3-2-1 angles are
(yaw, pitch, roll) with C = Rz(yaw) Ry(pitch) Rx(roll); quaternions are (w, x, y, z). The
model's own conversion, quaternion to direction cosines (sympy/CasADi), is
:func:`sloshgen.codegen.model.quat_to_dcm`.
"""

from __future__ import annotations

import math

import casadi as ca
import numpy as np

from sloshgen.codegen.model import Model, quat_to_dcm


def dcm_from_euler_321(yaw, pitch, roll) -> np.ndarray:
    """Direction cosines (body to inertial) of yaw-pitch-roll (3-2-1) angles in radians."""
    cy, sy, cp, sp, cr, sr = (math.cos(yaw), math.sin(yaw), math.cos(pitch), math.sin(pitch),
                              math.cos(roll), math.sin(roll))
    Rz = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]])
    Ry = np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])
    Rx = np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]])
    return Rz @ Ry @ Rx


def dcm_from_euler_321_stack(angles) -> np.ndarray:
    """:func:`dcm_from_euler_321` of each row (yaw, pitch, roll) [rad] of ``angles`` (n, 3): (n, 3, 3)."""
    a = np.atleast_2d(np.asarray(angles, dtype=float))
    cy, sy, cp, sp, cr, sr = (np.cos(a[:, 0]), np.sin(a[:, 0]), np.cos(a[:, 1]), np.sin(a[:, 1]),
                              np.cos(a[:, 2]), np.sin(a[:, 2]))
    C = np.empty((a.shape[0], 3, 3))
    C[:, 0, 0], C[:, 0, 1], C[:, 0, 2] = cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr
    C[:, 1, 0], C[:, 1, 1], C[:, 1, 2] = sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr
    C[:, 2, 0], C[:, 2, 1], C[:, 2, 2] = -sp, cp * sr, cp * cr
    return C


def dcm_from_euler_321_sx(yaw, pitch, roll):
    """:func:`dcm_from_euler_321` of CasADi expressions (SX, MX or DM) [rad]."""
    cy, sy, cp, sp, cr, sr = (ca.cos(yaw), ca.sin(yaw), ca.cos(pitch), ca.sin(pitch), ca.cos(roll), ca.sin(roll))
    Rz = ca.vertcat(ca.horzcat(cy, -sy, 0), ca.horzcat(sy, cy, 0), ca.horzcat(0, 0, 1))
    Ry = ca.vertcat(ca.horzcat(cp, 0, sp), ca.horzcat(0, 1, 0), ca.horzcat(-sp, 0, cp))
    Rx = ca.vertcat(ca.horzcat(1, 0, 0), ca.horzcat(0, cr, -sr), ca.horzcat(0, sr, cr))
    return ca.mtimes([Rz, Ry, Rx])


#: 1 + tr R below which the attitude error is taken at this floor (an error of 180 deg, where the
#: error's axis is undefined): keeps the controller's measurement finite.
ERROR_FLOOR = 1e-12


def attitude_error(C_target, C):
    """The attitude error vector of the controllers (docs/control.md): twice the vector part of
    the quaternion of the error rotation R = C_target^T C (the body's attitude relative to the
    target's, body components), taken with a non-negative scalar part, so
    e = vee(R - R^T) / sqrt(1 + tr R), |e| = 2 sin(angle / 2) with ``angle`` the rotation angle of
    :func:`rotation_angle`; e is the rotation vector to first order. CasADi expressions."""
    R = ca.mtimes(C_target.T, C)
    v = ca.vertcat(R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1])
    return v / ca.sqrt(ca.fmax(1 + R[0, 0] + R[1, 1] + R[2, 2], ERROR_FLOOR))


def rotation_angle(Ca: np.ndarray, Cb: np.ndarray) -> np.ndarray:
    """The angle [rad, 0..pi] of the rotation between attitudes ``Ca`` and ``Cb`` (direction
    cosines, (3, 3) or stacks (n, 3, 3)): the attitude error of every report. From R = Ca^T Cb as
    atan2(|vee(R - R^T)| / 2, (tr R - 1) / 2), accurate at small angles and near pi alike."""
    R = np.einsum("...ji,...jk->...ik", np.asarray(Ca, dtype=float), np.asarray(Cb, dtype=float))
    v = np.stack([R[..., 2, 1] - R[..., 1, 2], R[..., 0, 2] - R[..., 2, 0], R[..., 1, 0] - R[..., 0, 1]], axis=-1)
    return np.arctan2(np.linalg.norm(v, axis=-1) / 2, (np.trace(R, axis1=-2, axis2=-1) - 1) / 2)


def euler_321_from_dcm(C: np.ndarray) -> np.ndarray:
    """(yaw, pitch, roll) in rad of direction cosines ``C``: one (3, 3) matrix or a stack
    (n, 3, 3) of them (then (n, 3) angles)."""
    C = np.asarray(C)
    return np.stack([np.arctan2(C[..., 1, 0], C[..., 0, 0]), -np.arcsin(np.clip(C[..., 2, 0], -1.0, 1.0)),
                     np.arctan2(C[..., 2, 1], C[..., 2, 2])], axis=-1)


def quat_from_dcm(C: np.ndarray) -> np.ndarray:
    """The unit quaternion (w, x, y, z) of direction cosines ``C``."""
    w = math.sqrt(max(0.0, 1 + C[0, 0] + C[1, 1] + C[2, 2])) / 2
    if w > 1e-3:
        return np.array([w, (C[2, 1] - C[1, 2]) / (4 * w), (C[0, 2] - C[2, 0]) / (4 * w),
                         (C[1, 0] - C[0, 1]) / (4 * w)])
    k = int(np.argmax(np.diag(C)))
    i, j = (k + 1) % 3, (k + 2) % 3
    s = math.sqrt(1 + C[k, k] - C[i, i] - C[j, j]) * 2
    q = np.zeros(4)
    q[0] = (C[j, i] - C[i, j]) / s
    q[1 + k] = s / 4
    q[1 + i] = (C[i, k] + C[k, i]) / s
    q[1 + j] = (C[j, k] + C[k, j]) / s
    return q


def dcm_from_state(m: Model, x):
    """C (body -> inertial components) from the state, in any of the model's conventions."""
    lay = {e.name: (off, e.size) for e, off in m.layout_x.offsets()}
    if "q" in lay:
        o, _ = lay["q"]
        return quat_to_dcm(x[o:o + 4])
    if "E" in lay:
        o, _ = lay["E"]
        return ca.reshape(x[o:o + 9], 3, 3).T
    o, _ = lay["C"]
    return ca.reshape(x[o:o + 9], 3, 3)

