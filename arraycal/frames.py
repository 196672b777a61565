"""Frames and attitude angles (paper eq. 1).

Conventions, pinned by ``tests/test_frames.py``:

- geographic frame g: x east, y north, z up (ENU);
- body frame b (coil or sensor): x starboard, y forward, z up;
- heading psi clockwise from north (positive to starboard), pitch theta bow up positive,
  roll phi starboard down positive;
- ``world2body(psi, theta, phi)`` is C_g^b, mapping a geographic vector into body axes,
  ``r_b = C_g^b r_g``; its transpose C_b^g maps body to geographic.

Angles are radians inside the package; degrees appear only at the file and CLI edge.
Matrices are nested 3x3 lists of elementwise expressions, so every function here works on floats,
numpy arrays of any shape (broadcast) and casadi symbols alike.
"""

import numpy as np

from ._backend import xp


def world2body(heading, pitch, roll):
    """C_g^b of eq. (1) as a nested 3x3 list (rows), angles in radians."""
    m = xp(heading, pitch, roll)
    cp, sp = m.cos(heading), m.sin(heading)
    ct, st = m.cos(pitch), m.sin(pitch)
    cr, sr = m.cos(roll), m.sin(roll)
    return [
        [cr * cp + sr * st * sp, -cr * sp + sr * st * cp, -sr * ct],
        [ct * sp, ct * cp, st],
        [sr * cp - cr * st * sp, -sr * sp - cr * st * cp, cr * ct],
    ]


def rotate(c, v):
    """``c @ v`` for a nested 3x3 matrix ``c`` and a 3-sequence ``v`` of components."""
    return [c[i][0] * v[0] + c[i][1] * v[1] + c[i][2] * v[2] for i in range(3)]


def rotate_t(c, v):
    """``c.T @ v`` for a nested 3x3 matrix ``c`` and a 3-sequence ``v`` of components."""
    return [c[0][i] * v[0] + c[1][i] * v[1] + c[2][i] * v[2] for i in range(3)]


def world2body_matrix(heading, pitch, roll):
    """C_g^b as a numpy array of shape (..., 3, 3), angles in radians (broadcast)."""
    c = world2body(*np.broadcast_arrays(*(np.asarray(a, float) for a in (heading, pitch, roll))))
    return np.moveaxis(np.array(c, dtype=float), (0, 1), (-2, -1))


def matrix2angles(c):
    """Angles (heading in [0, 2 pi), pitch, roll) in radians of a C_g^b of shape (..., 3, 3).

    Inverse of eq. (1) for pitch in (-pi/2, pi/2). At pitch = +-pi/2 (gimbal lock) heading and roll
    are not separable; roll is then set to 0 and heading carries the whole rotation about the axis.
    """
    c = np.asarray(c, float)
    pitch = np.arcsin(np.clip(c[..., 1, 2], -1.0, 1.0))
    heading = np.arctan2(c[..., 1, 0], c[..., 1, 1])
    roll = np.arctan2(-c[..., 0, 2], c[..., 2, 2])
    locked = np.hypot(c[..., 0, 2], c[..., 2, 2]) < 1e-12
    if np.any(locked):
        # C[0] = [cos(h - s r), -sin(h - s r), 0] with s = sign(pitch): with roll 0 heading = atan2
        heading = np.where(locked, np.arctan2(-c[..., 0, 1], c[..., 0, 0]), heading)
        roll = np.where(locked, 0.0, roll)
    return np.mod(heading, 2 * np.pi), pitch, roll


def wrap_deg(angle_deg, low=0.0):
    """Wrap degrees into [low, low + 360)."""
    return np.mod(np.asarray(angle_deg, float) - low, 360.0) + low


def angle_diff_deg(a_deg, b_deg):
    """Smallest signed difference a - b in degrees, in [-180, 180)."""
    return wrap_deg(np.asarray(a_deg, float) - np.asarray(b_deg, float), -180.0)


def pose_m_deg(pose):
    """A pose (or its sigma) (..., 6) in m and rad as m and deg: the files' and the CLI's
    units."""
    pose = np.asarray(pose, float)
    return np.concatenate([pose[..., :3], np.degrees(pose[..., 3:])], axis=-1)


def cov_m_deg(cov):
    """A pose covariance (..., 6, 6) in m and rad as m and deg."""
    d = np.array([1, 1, 1] + [180 / np.pi] * 3)
    return np.asarray(cov) * np.outer(d, d)
