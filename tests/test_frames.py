"""Eq. (1) conventions pinned with unit vectors, and properties of the attitude matrix."""

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from arraycal.frames import angle_diff_deg, matrix2angles, world2body_matrix

EAST, NORTH, UP = np.eye(3)


def body_axes_in_world(h_deg, p_deg, r_deg):
    """Columns of C_b^g: starboard, forward, up axes of the body in ENU."""
    c = world2body_matrix(*np.radians([h_deg, p_deg, r_deg]))
    return c.T[:, 0], c.T[:, 1], c.T[:, 2]


def test_zero_attitude_is_identity():
    np.testing.assert_allclose(world2body_matrix(0, 0, 0), np.eye(3), atol=1e-15)


def test_heading_90_puts_forward_on_east():
    stbd, fwd, up = body_axes_in_world(90, 0, 0)
    np.testing.assert_allclose(fwd, EAST, atol=1e-15)
    np.testing.assert_allclose(stbd, -NORTH, atol=1e-15)  # starboard of an east-going boat
    np.testing.assert_allclose(up, UP, atol=1e-15)


def test_heading_is_clockwise_from_north():
    _, fwd, _ = body_axes_in_world(45, 0, 0)
    np.testing.assert_allclose(fwd, [np.sqrt(0.5), np.sqrt(0.5), 0], atol=1e-15)


def test_pitch_raises_the_bow():
    _, fwd, _ = body_axes_in_world(0, 10, 0)
    assert fwd[2] > 0
    np.testing.assert_allclose(fwd, [0, np.cos(np.radians(10)), np.sin(np.radians(10))], atol=1e-15)


def test_roll_lowers_starboard():
    stbd, _, up = body_axes_in_world(0, 0, 10)
    assert stbd[2] < 0
    np.testing.assert_allclose(
        stbd, [np.cos(np.radians(10)), 0, -np.sin(np.radians(10))], atol=1e-15
    )
    assert up[0] > 0  # the mast leans to starboard


def test_maps_geographic_to_body():
    # a boat heading east sees a north-pointing vector on its port side (-x_b)
    c = world2body_matrix(np.radians(90), 0, 0)
    np.testing.assert_allclose(c @ NORTH, [-1, 0, 0], atol=1e-15)


angles = st.tuples(st.floats(0, 360), st.floats(-89.9, 89.9), st.floats(-179.9, 179.9))


@given(angles)
def test_orthonormal_with_unit_determinant(a):
    c = world2body_matrix(*np.radians(a))
    np.testing.assert_allclose(c @ c.T, np.eye(3), atol=1e-14)
    assert np.linalg.det(c) == pytest.approx(1.0, abs=1e-14)


@given(angles)
def test_angles_round_trip(a):
    h, p, r = np.degrees(matrix2angles(world2body_matrix(*np.radians(a))))
    assert abs(angle_diff_deg(h, a[0])) < 1e-7
    assert p == pytest.approx(a[1], abs=1e-7)
    assert abs(angle_diff_deg(r, a[2])) < 1e-7


@given(st.floats(0, 360), st.sampled_from([-90.0, 90.0]), st.floats(-180, 180))
def test_gimbal_lock_gives_the_same_matrix(h, p, r):
    c = world2body_matrix(*np.radians([h, p, r]))
    back = world2body_matrix(*matrix2angles(c))
    np.testing.assert_allclose(back, c, atol=1e-9)


def test_broadcasts_over_arrays():
    h = np.radians(np.linspace(0, 350, 7))
    c = world2body_matrix(h, 0.1, -0.2)
    assert c.shape == (7, 3, 3)
    np.testing.assert_allclose(c[3], world2body_matrix(h[3], 0.1, -0.2))
