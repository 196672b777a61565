"""The measurement model: invariances of the scene, and the sensor-error model."""

import casadi as ca
import numpy as np

from arraycal.frames import world2body_matrix
from arraycal.model import CoilGeometry, coil_field_sensor, distort, predict_coil_field

COIL = CoilGeometry()
RNG = np.random.default_rng(7)
SENSOR = np.array([-5.0, -5.0, -30.0, *np.radians([60.0, 10.0, 10.0])])
COILS = np.column_stack(
    [
        RNG.uniform(-40, 40, (50, 2)),
        RNG.uniform(-0.3, 0.3, 50),
        np.radians(RNG.uniform(0, 360, 50)),
        np.radians(RNG.uniform(-10, 10, 50)),
        np.radians(RNG.uniform(-15, 15, 50)),
    ]
)


def test_moving_coil_and_sensor_together_changes_nothing():
    shift = np.array([123.0, -45.0, 6.0, 0, 0, 0])
    a = predict_coil_field(SENSOR, COILS, 5000.0)
    b = predict_coil_field(SENSOR + shift, COILS + shift, 5000.0)
    np.testing.assert_allclose(a, b, rtol=1e-9, atol=1e-10)


def test_turning_the_whole_scene_about_the_vertical_changes_nothing():
    # rotate positions about z by d and add d to every heading: sensor-axis readings are the same
    d = np.radians(37.0)
    rot = np.array([[np.cos(d), np.sin(d), 0], [-np.sin(d), np.cos(d), 0], [0, 0, 1]])

    def turned(p):
        p = np.atleast_2d(p)
        return np.column_stack([p[:, :3] @ rot.T, p[:, 3] + d, p[:, 4:]])

    a = predict_coil_field(SENSOR, COILS, 5000.0)
    b = predict_coil_field(turned(SENSOR)[0], turned(COILS), 5000.0)
    np.testing.assert_allclose(a, b, rtol=1e-9, atol=1e-10)


def test_sensor_axes_field_is_the_rotated_world_field():
    level = SENSOR.copy()
    level[3:] = 0
    b_world = predict_coil_field(level, COILS, 5000.0)
    c = world2body_matrix(*SENSOR[3:])
    np.testing.assert_allclose(
        predict_coil_field(SENSOR, COILS, 5000.0), b_world @ c.T, rtol=1e-12, atol=1e-12
    )


def test_field_magnitude_near_120_nT_above_the_sensor():
    above = np.array([[SENSOR[0], SENSOR[1], 0.0, 0, 0, 0]])
    assert 119.0 < np.linalg.norm(predict_coil_field(SENSOR, above, 5000.0)) < 121.0


def test_casadi_and_numpy_give_the_same_prediction():
    s, c = ca.SX.sym("s", 6), ca.SX.sym("c", 6)
    f = ca.Function(
        "f",
        [s, c],
        [
            ca.vertcat(
                *coil_field_sensor([s[i] for i in range(6)], [c[i] for i in range(6)], COIL, 5000.0)
            )
        ],
    )
    ref = predict_coil_field(SENSOR, COILS, 5000.0)
    for k in range(0, 50, 7):
        np.testing.assert_allclose(np.asarray(f(SENSOR, COILS[k])).ravel(), ref[k], rtol=1e-13)


def test_distort_is_identity_without_errors_and_pins_its_conventions():
    b = [np.array([1000.0]), np.array([-2000.0]), np.array([40000.0])]
    np.testing.assert_allclose(np.ravel(distort(b)), [1000, -2000, 40000])
    out = distort(b, scale=(0.01, 0, 0))
    assert out[0][0] == 1010.0
    out = distort(b, nonorth=(0.001, 0, 0))  # y axis tilted toward x
    assert out[1][0] == -2000.0 + 0.001 * 1000.0
    # linearity: zero at 0 and full scale, peak e * FS at FS / sqrt(3)
    fs = 100_000.0
    x = [np.array([0.0, fs / np.sqrt(3), fs])] * 3
    dev = distort(x, linearity=(5e-4, 0, 0), full_scale_nT=fs)[0] - x[0]
    np.testing.assert_allclose(dev, [0, 5e-4 * fs, 0], atol=1e-9)
