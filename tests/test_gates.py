"""The goodness-of-fit gates (``arraycal.gates``) as twin experiments: a clean pass fits; wrong
metadata or a stretch of bad navigation makes the sensor ``misfit`` (never ``ok``), with a note
that points at the cause; the planner plans no line for a misfit sensor."""

import warnings
from dataclasses import replace

import numpy as np
import pytest

from arraycal.api import solve_passes
from arraycal.cli.common import exit_code
from arraycal.data import Nav, Series
from arraycal.errors import EXIT_MISFIT
from arraycal.model import CoilGeometry
from arraycal.plan import followup_plan
from arraycal.scenario import load_scenario
from arraycal.settings import SolveSettings, Survey
from arraycal.simulate import simulate

from .conftest import ROOT, scenario

pytestmark = pytest.mark.filterwarnings("ignore::UserWarning")


@pytest.fixture(scope="module")
def paper_pass():
    passes, truth, _ = simulate(scenario(), "H-H(5)", seed=2)
    return passes, truth


def _solve(passes, layout=None, **settings):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return solve_passes(passes, SolveSettings(**settings), layout=layout)


def test_a_clean_pass_passes_the_gates(paper_pass):
    passes, _ = paper_pass
    s = _solve(passes).sensors[0]
    assert s.status == "ok" and not s.fit.failed
    assert max(s.fit.chi2_per_dof.values()) < 1.2


def test_wrong_turns_is_misfit_not_ok(paper_pass):
    """turns 160 for 200: the moment scale needs +25 %, its bound is 20 %."""
    passes, truth = paper_pass
    wrong = [replace(p, coil=CoilGeometry(p.coil.side_x_m, p.coil.side_y_m, 160)) for p in passes]
    sol = _solve(wrong)
    s = sol.sensors[0]
    assert s.status == "misfit" and "moment scale" in s.note and "bound" in s.note
    assert sol.moment_scale.at_bound
    assert np.linalg.norm(s.pose[:3] - truth.pose[0, :3]) > 3 * s.sigma_position_m  # it is wrong


def test_one_line_of_bad_navigation_is_misfit(paper_pass):
    """With two crossing lines the bad one pulls the pose so that both misfit; the note names
    the worst (locating the line needs more lines: the array test below)."""
    passes, _ = paper_pass
    p = passes[0]
    on = p.nav.current_A != 0
    k0 = int(np.flatnonzero(np.diff(on.astype(int)) == 1)[0]) + 1
    k1 = k0 + int(np.flatnonzero(~on[k0:])[0])
    pose = p.nav.pose.copy()
    pose[k0:k1, 0] += 5.0  # a bad RTK fix: the first line 5 m east
    s = _solve([replace(p, nav=Nav(p.nav.time_s, pose, p.nav.current_A))]).sensors[0]
    assert s.status == "misfit"
    worst = max(s.fit.lines, key=lambda ln: ln.chi2_per_dof)
    assert f"worst line {worst.line} of {p.name} ({worst.start_s:.1f}-" in s.note


def test_a_bad_line_in_an_array_survey_is_named():
    """Navigation 5 m off on one line of a 24-sensor survey: the sensors that see it misfit,
    and the note names that line as the likely cause."""
    sc = load_scenario(ROOT / "scenarios" / "array24.toml")
    passes, truth, layout = simulate(sc, "L-L(5)", seed=1, noise_seed=0)
    p = passes[0]
    on = p.nav.current_A != 0
    k0 = int(np.flatnonzero(np.diff(on.astype(int)) == 1)[0]) + 1
    k1 = k0 + int(np.flatnonzero(~on[k0:])[0])
    pose = p.nav.pose.copy()
    pose[k0:k1, 0] += 5.0
    sol = _solve([replace(p, nav=Nav(p.nav.time_s, pose, p.nav.current_A))], layout)
    index = truth.ids
    for s in sol.sensors:
        err = np.linalg.norm(s.pose[:3] - truth.pose[index.index(s.sensor_id), :3])
        assert s.status != "ok" or err < 3 * s.sigma_position_m, s.sensor_id  # never ok and wrong
    named = [s for s in sol.sensors if s.status == "misfit" and "navigation" in s.note]
    assert named and all(f"line 1 of {p.name}" in s.note for s in named)


def test_a_monitor_in_the_wrong_units_fails_every_sensor_of_an_array():
    sc = load_scenario(ROOT / "scenarios" / "array24.toml")
    passes, truth, layout = simulate(sc, "L-L(5)", seed=1, noise_seed=0)
    bad = [replace(p, monitor=Series(p.monitor.time_s, 3 * p.monitor.b_nT)) for p in passes]
    # subtracted as it is (no transfer estimated): every sensor misfits alike
    sol = _solve(bad, layout, fluctuation=False)
    assert {s.status for s in sol.sensors} == {"misfit"}
    assert all("every sensor misfits alike" in s.note for s in sol.sensors)
    assert exit_code(s.status for s in sol.sensors) == EXIT_MISFIT


def test_a_monitor_in_the_wrong_units_is_estimated_and_said():
    sc = load_scenario(ROOT / "scenarios" / "array24.toml")
    passes, truth, layout = simulate(sc, "L-L(5)", seed=1, noise_seed=0)
    bad = [replace(p, monitor=Series(p.monitor.time_s, 3 * p.monitor.b_nT)) for p in passes]
    with pytest.warns(UserWarning, match="3.0 times the array's"):
        sol = solve_passes(bad, layout=layout)
    gain = sol.passes[0].fluctuation.transfer.gain
    assert np.allclose(gain, 3.0, rtol=0.01), gain
    assert {s.status for s in sol.sensors} == {"ok"}


def test_the_follow_up_plans_no_line_for_a_misfit_sensor():
    sc = load_scenario(ROOT / "scenarios" / "array24.toml")
    layout = simulate(sc, "L-L(5)", seed=1, noise_seed=0)[2]
    nan6 = np.full((6, 6), np.nan)
    solved = {sid: (None, nan6, "ok") for sid in layout.ids}
    solved[layout.ids[0]] = (None, nan6, "misfit")
    plan = followup_plan(layout, solved, Survey())
    first = layout.ids[0]
    assert "misfit in the solve" in plan.notes[first]
    assert all(first not in ln.purpose.split() for ln in plan.lines)
