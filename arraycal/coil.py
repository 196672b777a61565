"""Magnetic field of a rectangular coil (paper eqs. 3-5), in the coil's own frame.

The coil lies in its x_b-y_b plane, centred at the origin, side ``side_x`` along x_b and ``side_y``
along y_b. A positive current makes a moment along +z_b (right-hand rule; counter-clockwise seen
from +z_b), of magnitude ``ampere_turns * side_x * side_y``. The formula as printed in the paper
gives the opposite sign (see ``docs/model.md``), so it is used here with its sign
flipped; ``tests/test_coil.py`` checks it against numerical Biot-Savart integration and magpylib.

Units: metres, ampere-turns, field in nanotesla.
"""

import numpy as np

from ._backend import xp

MU0 = 4e-7 * np.pi  # vacuum permeability, T m / A (the package uses the classical value)
_NT = 1e9  # tesla -> nanotesla


def coil_field_components(x0, y0, z0, *, side_x, side_y, ampere_turns):
    """Field (bx, by, bz) in nT at coil-frame point (x0, y0, z0) in metres.

    Elementwise kernel: works on floats, broadcast numpy arrays and casadi symbols. It is singular
    on the wire itself (and on the extensions of the sides in the coil plane, where it is 0/0 in
    floating point); callers keep points away from the coil plane.
    """
    m = xp(x0, y0, z0, ampere_turns)
    x1, x2 = x0 - side_x / 2, x0 + side_x / 2
    y1, y2 = y0 - side_y / 2, y0 + side_y / 2
    z2 = z0 * z0
    v1, v2, v3, v4 = z2 + x1 * x1, z2 + x2 * x2, z2 + y1 * y1, z2 + y2 * y2
    u1, u2 = m.sqrt(v1 + y1 * y1), m.sqrt(v1 + y2 * y2)
    u3, u4 = m.sqrt(v2 + y1 * y1), m.sqrt(v2 + y2 * y2)
    # minus the printed eqs. 3-5: moment along +z_b for positive current
    k = -MU0 * _NT / (4 * np.pi) * ampere_turns
    bx = k * z0 * ((y1 / u1 - y2 / u2) / v1 + (y2 / u4 - y1 / u3) / v2)
    by = k * z0 * ((x1 / u1 - x2 / u3) / v3 + (x2 / u4 - x1 / u2) / v4)
    bz = k * (
        x1 * y2 / u2 * (1 / v1 + 1 / v4)
        + x2 * y1 / u3 * (1 / v2 + 1 / v3)
        - x1 * y1 / u1 * (1 / v1 + 1 / v3)
        - x2 * y2 / u4 * (1 / v2 + 1 / v4)
    )
    return bx, by, bz


def coil_field(points_m, side_x=1.8, side_y=1.8, ampere_turns=5000.0):
    """Field of the coil in nT, shape (N, 3), at coil-frame points ``points_m`` of shape (N, 3).

    ``ampere_turns`` may be a scalar or have shape (N,).
    """
    p = np.atleast_2d(np.asarray(points_m, float))
    if p.shape[-1] != 3:
        raise ValueError(f"points_m must have shape (N, 3), got {p.shape}")
    return np.stack(
        coil_field_components(
            p[:, 0],
            p[:, 1],
            p[:, 2],
            side_x=side_x,
            side_y=side_y,
            ampere_turns=np.asarray(ampere_turns, float),
        ),
        axis=-1,
    )


def dipole_field(points_m, moment_Am2):
    """Field in nT, shape (N, 3), of a point dipole at the origin, moment (3,) in A m^2."""
    p = np.atleast_2d(np.asarray(points_m, float))
    mvec = np.asarray(moment_Am2, float)
    r = np.linalg.norm(p, axis=-1, keepdims=True)
    rhat = p / r
    return MU0 * _NT / (4 * np.pi) * (3 * rhat * (rhat @ mvec)[:, None] - mvec) / r**3
