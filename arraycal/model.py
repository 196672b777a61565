"""The measurement model (paper section 2.2): one forward model for simulate, solve and Fisher.

For a sensor at position p_s with attitude giving C_g^s, and a coil at p_c with attitude C_g^b::

    r_b  = C_g^b (p_s - p_c)            sensor seen from the coil, coil axes
    B_b  = coil_field(r_b)              eqs. 3-5, moment along +z_b for positive current
    B_s  = C_g^s (C_g^b)^T B_b          coil field in sensor axes
    meas = distort(B_s + C_g^s (B_stable + dB_geo)) + noise

A pose is the 6-sequence (x, y, z, heading, pitch, roll) in metres and radians; each entry may be
a float, a numpy array (broadcast over samples) or a casadi symbol. Fields are in nanotesla.
"""

from dataclasses import dataclass

import numpy as np

from .coil import coil_field_components
from .frames import rotate, rotate_t, world2body


@dataclass(frozen=True)
class CoilGeometry:
    """Rectangular coil: sides in metres (x_b starboard, y_b forward) and number of turns."""

    side_x_m: float = 1.8
    side_y_m: float = 1.8
    turns: int = 200


def coil_field_world(sensor_xyz, coil_pose, coil, ampere_turns, *, cgb=None):
    """Coil field (3 components, nT) in geographic axes at the sensor position; ``cgb``, if
    given, is the coil's C_g^b (a 3 x 3 matrix) in place of its attitude (``coil_pose[3:6]``)."""
    if cgb is None:
        cgb = world2body(*coil_pose[3:6])
    else:
        cgb = [[cgb[i, j] for j in range(3)] for i in range(3)]
    r_b = rotate(cgb, [sensor_xyz[i] - coil_pose[i] for i in range(3)])
    b_b = coil_field_components(
        *r_b, side_x=coil.side_x_m, side_y=coil.side_y_m, ampere_turns=ampere_turns
    )
    return rotate_t(cgb, b_b)


def world2sensor(sensor_pose, v_world):
    """Rotate a geographic vector (3 components) into the sensor's axes."""
    return rotate(world2body(*sensor_pose[3:6]), v_world)


def coil_field_sensor(sensor_pose, coil_pose, coil, ampere_turns):
    """Coil field (3 components, nT) in the sensor's axes: eqs. 6-8 of the paper."""
    return world2sensor(
        sensor_pose, coil_field_world(sensor_pose[:3], coil_pose, coil, ampere_turns)
    )


def measurement(sensor_pose, coil_pose, coil, ampere_turns, *, field_world, **sensor_errors):
    """The reading (3 components, sensor axes, nT) of a sensor at ``sensor_pose`` while the coil
    at ``coil_pose`` carries ``ampere_turns``, in the geographic field ``field_world`` (3
    components, ENU): ``distort`` (with ``sensor_errors``: its scale, nonorth, linearity,
    full_scale_nT) of the coil field plus that field turned into the sensor's axes. The one
    measurement equation of the simulator and the estimator."""
    coil_b = coil_field_sensor(sensor_pose, coil_pose, coil, ampere_turns)
    earth_b = world2sensor(sensor_pose, field_world)
    return distort([coil_b[i] + earth_b[i] for i in range(3)], **sensor_errors)


def distort(
    b,
    scale=(0.0, 0.0, 0.0),
    nonorth=(0.0, 0.0, 0.0),
    *,
    linearity=(0.0, 0.0, 0.0),
    full_scale_nT=100_000.0,
):
    """Reading of a real three-axis magnetometer for the field ``b`` (3 components, sensor axes).

    - ``nonorth`` = (a_yx, a_zx, a_zy), radians: the y axis is tilted by a_yx toward x, the z axis
      by a_zx toward x and a_zy toward y (lower-triangular form: the rotation part of a general
      axis distortion is the sensor's attitude, so it is left out here);
    - ``scale`` = per-axis scale-factor errors (relative), reading = (1 + s) * projected field;
    - ``linearity`` = per-axis integral non-linearity, relative to full scale: an odd cubic
      deviation ``e * FS * (3 sqrt(3) / 2) * u (1 - u^2)``, u = b / FS, which is 0 at 0 and +-FS
      and peaks at ``e * FS`` at u = 1 / sqrt(3).
    """
    a_yx, a_zx, a_zy = nonorth
    proj = [b[0], a_yx * b[0] + b[1], a_zx * b[0] + a_zy * b[1] + b[2]]
    out = []
    for i in range(3):
        u = proj[i] / full_scale_nT
        inl = linearity[i] * full_scale_nT * (3 * np.sqrt(3) / 2) * u * (1 - u * u)
        out.append((1 + scale[i]) * proj[i] + inl)
    return out


def as_components(array):
    """Split an (N, k) numpy array into a list of k arrays of shape (N,)."""
    a = np.asarray(array, float)
    return [a[..., i] for i in range(a.shape[-1])]


def predict_coil_field(sensor_pose, coil_poses, ampere_turns, coil=CoilGeometry()):
    """Numpy convenience: coil field in sensor axes, shape (N, 3), nT.

    ``sensor_pose`` (6,) in metres/radians, ``coil_poses`` (N, 6), ``ampere_turns`` (N,) or scalar.
    """
    b = coil_field_sensor(
        list(np.asarray(sensor_pose, float)),
        as_components(coil_poses),
        coil,
        np.asarray(ampere_turns, float),
    )
    return np.stack(np.broadcast_arrays(*b), axis=-1)
