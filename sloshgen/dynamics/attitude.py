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

