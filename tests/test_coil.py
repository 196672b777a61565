"""The coil field (eqs. 3-5, sign as in paper-model.md) against independent computations."""

import casadi as ca
import magpylib as magpy
import numpy as np
import pytest
from scipy.integrate import quad

from arraycal.coil import MU0, coil_field, coil_field_components, dipole_field

A, B, NI = 1.8, 1.8, 5000.0  # the paper's coil: 200 turns x 25 A


def corners(a=A, b=B):
    """Counter-clockwise seen from +z: positive current gives a moment along +z."""
    return np.array(
        [
            (-a / 2, -b / 2, 0),
            (a / 2, -b / 2, 0),
            (a / 2, b / 2, 0),
            (-a / 2, b / 2, 0),
            (-a / 2, -b / 2, 0),
        ]
    )


def biot_savart_quad(point, a=A, b=B, current=NI):
    """Field (nT) by adaptive numerical integration of dB = mu0 I / 4 pi dl x r / |r|^3."""
    v = corners(a, b)
    total = np.zeros(3)
    for p0, p1 in zip(v[:-1], v[1:]):
        dl = p1 - p0

        def integrand(s, k, p0=p0, dl=dl):
            r = point - (p0 + s * dl)
            return np.cross(dl, r)[k] / np.linalg.norm(r) ** 3

        total += [
            quad(integrand, 0, 1, args=(k,), epsabs=0, epsrel=1e-13, limit=200)[0] for k in range(3)
        ]
    return MU0 / (4 * np.pi) * current * total * 1e9


def random_points(n, rmin, rmax, seed):
    rng = np.random.default_rng(seed)
    d = np.exp(rng.uniform(np.log(rmin), np.log(rmax), n))
    u = rng.normal(size=(n, 3))
    u /= np.linalg.norm(u, axis=1)[:, None]
    pts = u * d[:, None]
    # keep away from the coil plane near the wire, where the closed form is 0/0
    return pts[np.abs(pts[:, 2]) > 0.05 * d]


def test_on_axis_value_and_sign():
    b = coil_field([[0, 0, -30.0]])[0]
    assert b[2] == pytest.approx(119.784, abs=1e-3)  # paper-model.md: +119.8 nT for a +z moment
    np.testing.assert_allclose(b[:2], 0, atol=1e-12)


@pytest.mark.parametrize(
    "point",
    [
        (0.3, 0.2, 0.5),
        (1.2, -0.4, -0.6),
        (-3, 2, -5),
        (10, 20, -30),
        (-40, 35, -28),
        (0, 0, -300),
        (150, -200, -120),
    ],
)
def test_matches_numerical_biot_savart(point):
    point = np.array(point, float)
    ref = biot_savart_quad(point)
    got = coil_field(point[None])[0]
    assert np.linalg.norm(got - ref) <= 1e-9 * np.linalg.norm(ref)


def test_matches_magpylib_from_half_a_metre_to_300_m():
    loop = magpy.current.Polyline(current=NI, vertices=corners())
    pts = random_points(400, 0.5, 300.0, seed=1)
    assert len(pts) > 300
    ref = loop.getB(pts) * 1e9
    got = coil_field(pts)
    rel = np.linalg.norm(got - ref, axis=1) / np.linalg.norm(ref, axis=1)
    assert rel.max() < 1e-9


def test_rectangular_coil_against_magpylib():
    loop = magpy.current.Polyline(current=NI, vertices=corners(2.5, 1.0))
    pts = random_points(200, 0.5, 100.0, seed=2)
    ref = loop.getB(pts) * 1e9
    rel = np.linalg.norm(coil_field(pts, 2.5, 1.0, NI) - ref, axis=1) / np.linalg.norm(ref, axis=1)
    assert rel.max() < 1e-9


def test_far_field_is_the_dipole_of_moment_NIab():
    pts = random_points(200, 200.0, 2000.0, seed=3)
    moment = np.array([0, 0, NI * A * B])
    rel = np.linalg.norm(coil_field(pts) - dipole_field(pts, moment), axis=1) / np.linalg.norm(
        dipole_field(pts, moment), axis=1
    )
    # the quadrupole correction vanishes for a square loop: next term ~ (a/r)^2
    assert rel.max() < 5 * (A / 200.0) ** 2


def test_scales_linearly_with_current():
    pts = random_points(50, 1.0, 50.0, seed=4)
    np.testing.assert_allclose(
        coil_field(pts, A, B, -3 * NI), -3 * coil_field(pts, A, B, NI), rtol=1e-14
    )


def test_casadi_trace_equals_numpy():
    x = ca.SX.sym("x", 3)
    f = ca.Function(
        "f",
        [x],
        [ca.vertcat(*coil_field_components(x[0], x[1], x[2], side_x=A, side_y=B, ampere_turns=NI))],
    )
    for p in random_points(20, 1.0, 100.0, seed=5):
        np.testing.assert_allclose(np.asarray(f(p)).ravel(), coil_field(p[None])[0], rtol=1e-13)
