"""Sensors that moved between passes (``arraycal.moved``), as twin experiments: the paper's
sensor surveyed twice, hours apart, with both crossing tracks each time, knocked between the
passes or not."""

import warnings

import numpy as np
import pytest
from scipy.stats import chi2

from arraycal.api import solve_passes
from arraycal.cli.common import exit_code
from arraycal.errors import EXIT_MOVED
from arraycal.settings import SolveSettings
from arraycal.simulate import simulate

from .conftest import scenario

pytestmark = pytest.mark.filterwarnings("ignore::UserWarning")


def two_passes(move=None):
    def modify(d):
        legs = d["passes"][0]["legs"]
        d["passes"] = [
            {"name": "day1", "start_time_s": 0.0, "legs": legs},
            {"name": "day2", "start_time_s": 86400.0, "legs": legs},
        ]
        if move:
            d["moves"] = [{"sensor": "S1", "pass": "day2", **move}]

    return scenario(modify)


def _solve(passes, **settings):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return solve_passes(passes, SolveSettings(**settings))


@pytest.mark.parametrize("move", [{"dx_m": 0.3}, {"dheading_deg": 1.5}])
def test_a_knocked_sensor_is_moved_with_its_latest_pose(move):
    sc = two_passes(move)
    passes, truth, _ = simulate(sc, "L-L(5)", seed=4)
    sol = _solve(passes)
    (s,) = sol.sensors
    assert s.status == "moved" and "moved between passes" in s.note
    assert s.movement.moved and s.movement.statistic > chi2.ppf(0.999, 6)
    assert [p for p, *_ in s.pass_poses] == ["day1", "day2"]
    # the reported pose is day 2's, within its 3 sigma of where the sensor was on day 2
    after = sc.sensor_pose_in("day2")[0]
    for (name, pose, cov, _), true in zip(s.pass_poses, (truth.pose[0], after)):
        e = pose[:3] - true[:3]
        assert np.linalg.norm(e) < 3 * np.sqrt(np.trace(cov[:3, :3])), name
    np.testing.assert_allclose(s.pose, s.pass_poses[-1][1])
    assert exit_code(x.status for x in sol.sensors) == EXIT_MOVED


def test_a_sensor_that_stayed_is_not_moved():
    passes, truth, _ = simulate(two_passes(), "L-L(5)", seed=4)
    (s,) = _solve(passes).sensors
    assert s.status == "ok" and s.movement is not None and not s.movement.moved
    assert s.movement.dof == 6


def test_assume_fixed_fits_one_pose():
    passes, _, _ = simulate(two_passes({"dx_m": 0.3}), "L-L(5)", seed=4)
    (s,) = _solve(passes, assume_fixed=True).sensors
    assert s.status != "moved" and not s.pass_poses
    assert s.movement.moved  # still tested and reported in solution.json, not acted on


def test_the_closed_form_chi_square_tail_is_scipys():
    from arraycal.moved import chi2_sf_even

    for x in (0.5, 3.0, 22.46, 40.0, 300.0):
        for dof in (6, 12, 18):
            assert chi2_sf_even(x, dof) == pytest.approx(chi2.sf(x, dof), rel=1e-9, abs=1e-300)


def test_a_moved_sensors_second_solve_asks_for_the_observations_again():
    """``estimate.solve`` given a function: called once, and again for the pass-by-pass solve
    of a sensor that moved; the same answer as from the list."""
    from arraycal.estimate import solve
    from arraycal.prepare import prepare

    passes, _, _ = simulate(two_passes({"dx_m": 0.3}), "L-L(5)", seed=4)
    obs, calls = prepare(passes), []

    def source():
        calls.append(1)
        return obs

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        a, b = solve(source), solve(obs)
    assert len(calls) == 2 and a.sensors[0].status == b.sensors[0].status == "moved"
    np.testing.assert_array_equal(a.sensors[0].pose, b.sensors[0].pose)
