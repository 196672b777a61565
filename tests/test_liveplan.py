"""The rolling plan of line by line (``arraycal.liveplan``): the lines sailed, the information
judged within the pass against a solve after one more line (a twin experiment on the small
replay pass), the cut of a line, the pruning and the order from the boat."""

import dataclasses

import numpy as np
import pytest

from arraycal.data import Nav
from arraycal.fisher import (
    line_information,
    nominal_pose,
    predict,
    quick_cov,
    sensor_prior_information,
)
from arraycal.geometry import PlanLine, SurveyArea
from arraycal.greedy import pooled_information, sensor_information, sensors_served
from arraycal.io.passdir import read_layout, read_pass
from arraycal.io.planfile import read_plan_config
from arraycal.live import cut_pass
from arraycal.liveplan import picture, rolling_plan, sailed_lines, tour, trimmed
from arraycal.nextline import short_of_target
from arraycal.plan import sailing_order
from arraycal.results import path_length_m, sailing_time_s
from arraycal.rounds import solve_passes
from arraycal.settings import PlanSettings, SolveSettings

from .replay import LINES, ends_of_lines, small_pass


def _sigmas(cov):
    return np.sqrt(np.trace(cov[:3, :3])), np.degrees(np.sqrt(np.diag(cov)[3:]).max())


@pytest.fixture(scope="module")
def two_lines_then_three(tmp_path_factory):
    """The small pass solved after its first two lines and after all three."""
    tmp = tmp_path_factory.mktemp("liveplan")
    source = small_pass(tmp)
    layout = read_layout(tmp / "layout.csv")
    config = read_plan_config(tmp / "plan.toml")
    target = config.settings.target
    settings = SolveSettings(
        target_position_m=target.position_m, target_attitude_deg=target.attitude_deg
    )
    p = read_pass(source)
    ends = ends_of_lines(source)
    two = cut_pass(p, ends[1] + 5.0)
    return (
        layout,
        config,
        two,
        solve_passes([two], settings, layout),
        solve_passes([p], settings, layout),
    )


def test_sailed_lines_are_the_coil_on_runs_from_first_to_last_position():
    t = np.arange(0.0, 60.0)
    pose = np.zeros((60, 6))
    pose[:, 0], pose[:, 1] = t, 2.0 * t  # the boat moves along x = y / 2
    on = ((t >= 5) & (t <= 20)) | ((t >= 30) & (t <= 59))

    class P:
        nav = Nav(t, pose, np.where(on, 25.0, 0.0))

    assert sailed_lines([P()]) == [((5.0, 10.0), (20.0, 40.0)), ((30.0, 60.0), (59.0, 118.0))]


def test_trimmed_cuts_a_line_to_the_sensors_short_it_serves_with_their_run_in():
    s = PlanSettings()
    poses = np.array([[50.0, 3.0, -20.0, 0, 0, 0], [-150.0, 0.0, -20.0, 0, 0, 0]])
    depth = np.array([20.0, 20.0])
    line = PlanLine("x", (-200.0, 0.0), (200.0, 0.0))
    cut = trimmed(line, [0], poses=poses, depth=depth, settings=s)
    run = s.run_in_depths * 20.0
    assert cut.start == pytest.approx((50.0 - run, 0.0)) and cut.end == pytest.approx((50 + run, 0))
    # a sensor the line does not pass within reach of: nothing to cut to
    assert trimmed(line, [1], poses=poses + [0, 30, 0, 0, 0, 0], depth=depth, settings=s) is None


def test_picture_is_the_solve_now_and_predicts_the_next_line_within_the_pass(two_lines_then_three):
    """Twin: after two lines, the picture's prediction of the third line against the solve of
    all three; and the prediction as a pass of its own with the solve's covariance as the
    prior (the follow-up's way) is the worse of the two."""
    layout, config, two, after2, after3 = two_lines_then_three
    survey, target = config.survey, config.settings.target
    short = short_of_target(layout, after2, target)
    pic = picture(layout, after2, [two], survey=survey, settings=config.settings, short=short)
    by2, by3 = after2.by_id(), after3.by_id()
    info = line_information([LINES[2]], pic.ids, pic.poses, survey, pass_name="live")
    now = quick_cov(pic.information)
    nxt = quick_cov(np.array(sensor_information(info, list(pic.information))))
    checked, errors = 0, []
    for k, sid in enumerate(pic.ids):
        s2, s3 = by2[sid], by3[sid]
        if s2.status not in ("ok", "weak") or s3.status not in ("ok", "weak") or k not in info[0]:
            continue
        checked += 1
        scale = pic.scale[k]
        solved = np.array([s2.sigma_position_m, s2.sigma_attitude_deg])
        if np.all((scale > 0.5) & (scale < 2.0)):  # not clipped: the solve's sigma now
            assert np.array(_sigmas(now[k])) * scale == pytest.approx(solved, rel=1e-9)
        actual = np.array([s3.sigma_position_m, s3.sigma_attitude_deg])
        within = np.array(_sigmas(nxt[k])) * scale
        prior = sensor_prior_information(survey, (np.nan, np.nan), np.linalg.inv(s2.cov))
        own = line_information([LINES[2]], pic.ids, pic.poses, survey, pass_name="next")
        apart = np.array(_sigmas(quick_cov(prior + own[0][k][1])))
        err_within = np.abs(np.log(within / actual))
        assert np.all(err_within < 0.4), (sid, within, actual)
        errors.append((err_within.sum(), np.abs(np.log(apart / actual)).sum()))
    assert checked >= 2
    err_within, err_apart = np.sum(errors, axis=0)
    assert err_within < err_apart


def test_rolling_plan_drops_a_line_far_from_every_sensor_short(two_lines_then_three):
    layout, config, two, after2, _ = two_lines_then_three
    short = short_of_target(layout, after2, config.settings.target)
    assert short  # the target (2 cm, 0.1 deg) is not met after two lines
    pic = picture(
        layout, after2, [two], survey=config.survey, settings=config.settings, short=short
    )
    away = PlanLine("away", (-110.0, -80.0), (-110.0, 80.0))
    third = PlanLine("third", *LINES[2])
    plan = rolling_plan(
        pic,
        [away, third],
        config.survey,
        area=config.area,
        settings=config.settings,
        boat=LINES[1][1],
    )
    assert plan.kind == "rolling" and plan.lines
    assert "away" not in {ln.track_id for ln in plan.lines}


def test_rolling_plan_takes_a_sensor_not_solved_yet_within_reach(two_lines_then_three):
    """A sensor the update has not solved (the coil has not passed close) needs a line within
    reach, even where a line farther off would bring its bound inside the target: the update
    solves a sensor only once the coil has passed close (``nextline.reached``)."""
    layout, config, two, after2, _ = two_lines_then_three
    sid = "A015"
    unsolved = dataclasses.replace(
        after2, sensors=[s for s in after2.sensors if s.sensor_id != sid]
    )
    survey = config.survey
    pic0 = picture(layout, unsolved, [two], survey=survey, settings=config.settings, short=[sid])
    k = pic0.ids.index(sid)
    depth = survey.coil_z_m - pic0.poses[:, 2]
    x, y = pic0.poses[k, :2]
    far = PlanLine("far", (x + depth[k], y - 60.0), (x + depth[k], y + 60.0))  # a depth off
    info = line_information([far.xy], pic0.ids, pic0.poses, survey, pass_name="live")
    now = _sigmas(quick_cov(pic0.information[k]))
    after = _sigmas(quick_cov(sensor_information(info, list(pic0.information))[k]))
    # the target between the bound now and after the far line: that line alone brings it inside
    position_m, attitude_deg = np.sqrt(np.multiply(now, after))
    settings = dataclasses.replace(
        config.settings, target_position_m=position_m, target_attitude_deg=attitude_deg
    )
    assert not sensors_served(far, [k], pic0.poses, depth, settings=settings)
    pic = picture(layout, unsolved, [two], survey=survey, settings=settings, short=[sid])
    assert k in pic.need and k in pic.close
    plan = rolling_plan(pic, [far], survey, area=config.area, settings=settings, boat=LINES[1][1])
    assert any(sensors_served(ln, [k], pic.poses, depth, settings=settings) for ln in plan.lines)


def test_tour_sails_no_longer_than_nearest_neighbour_from_the_boat():
    rng = np.random.default_rng(4)
    settings = PlanSettings()
    area = SurveyArea()

    class Survey:
        speed_mps = 2.0

    lines = [
        PlanLine(f"l{k}", tuple(a), tuple(a + rng.uniform(-80, 80, 2)))
        for k, a in enumerate(rng.uniform(-100, 100, (6, 2)))
    ]
    boat = (0.0, -150.0)

    def time_s(order):
        legs = [area.route(boat, order[0].start)]
        legs += [area.route(a.end, b.start) for a, b in zip(order[:-1], order[1:])]
        return sailing_time_s(order, path_length_m(legs), Survey, settings)

    best = tour(lines, boat, area=area, survey=Survey, settings=settings)
    assert sorted(ln.track_id for ln in best) == sorted(ln.track_id for ln in lines)
    assert time_s(best) <= time_s(sailing_order(lines, start=boat)) + 1e-9


def test_pooled_bound_is_the_joint_bound_of_the_lines_so_far(two_lines_then_three):
    """Each sensor's block pooled with what the others' data say of the shared parameters
    (``greedy.pooled_information``) gives the joint bound of ``fisher.predict`` (every sensor
    and the shared parameters estimated together), an independent computation: exactly for one
    line (its backgrounds the block's), on the safe side within a few per cent for two (a pass
    of two lines records three backgrounds, the block's prior counts one line's). Each block
    alone is well above it."""
    layout, config, *_ = two_lines_then_three
    survey = config.survey
    poses = nominal_pose(layout.pose)
    priors = np.array([sensor_prior_information(survey, s) for s in layout.sigma_hz_m])
    for lines, most in (([LINES[0]], 1e-6), (LINES[:2], 0.1)):
        info = line_information(list(lines), layout.ids, poses, survey, pass_name="p")
        data = np.array(sensor_information(info, list(np.zeros_like(priors))))
        joint = _position(predict(info, layout).cov)
        pooled = _position(quick_cov(pooled_information(info, priors))) / joint
        alone = _position(quick_cov(data + priors)) / joint
        assert np.all(pooled >= 1 - 1e-6) and np.all(pooled <= 1 + most), pooled
        assert np.median(alone) > 1.1


def _position(cov):
    return np.sqrt(np.einsum("kii->k", cov[:, :3, :3]))


def test_picture_bound_after_a_line_is_the_solves(two_lines_then_three):
    """The picture's information of a solved sensor agrees with the solve (``liveplan.agreed``):
    its pose bound is the solve's sigma, or a little smaller where the solve is the less sure in
    some direction (that part is left out: the picture's ``scale`` then takes the solve's
    sigma over the bound, at least 1), so a further line's gain starts from the solve. The
    block alone (before) is several times less sure than the solve after two lines."""
    layout, config, two, after2, _ = two_lines_then_three
    short = short_of_target(layout, after2, config.settings.target)
    pic = picture(
        layout, after2, [two], survey=config.survey, settings=config.settings, short=short
    )
    by_id = after2.by_id()
    ratios = []
    for k, sid in enumerate(pic.ids):
        s = by_id.get(sid)
        if s is None or s.status not in ("ok", "weak"):
            continue
        bound = quick_cov(pic.information[k])
        ratios.append(s.sigma_position_m / np.sqrt(np.trace(bound[:3, :3])))
    assert len(ratios) >= 2
    assert np.all(np.array(ratios) >= 1 - 1e-6) and np.all(np.array(ratios) < 1.5), ratios


def test_rolling_plan_sails_the_designs_lines_left_as_designed(two_lines_then_three):
    """While lines of the initial design (track ids L01, L02, ...) are left that serve a sensor
    short, the plan's first lines are those, as designed and in the design's order: not
    dropped, moved, cut or re-ordered from the boat (the two-pass loop's first day sails them
    so); one that serves no sensor short any more is dropped, and other lines come after."""
    layout, config, two, after2, _ = two_lines_then_three
    short = short_of_target(layout, after2, config.settings.target)
    pic = picture(
        layout, after2, [two], survey=config.survey, settings=config.settings, short=short
    )
    design = [
        PlanLine("L04", *LINES[0]),  # the farther from the boat, and sailed once already
        PlanLine("L05", (-110.0, -80.0), (-110.0, 80.0)),  # serves no sensor short
        PlanLine("L06", *LINES[2]),
    ]
    other = PlanLine("", (-50.0, 40.0), (-50.0, -40.0))
    plan = rolling_plan(
        pic,
        [other] + design,
        config.survey,
        area=config.area,
        settings=config.settings,
        boat=LINES[1][1],
    )
    assert [ln.track_id for ln in plan.lines[:2]] == ["L04", "L06"]
    assert [ln.xy for ln in plan.lines[:2]] == [LINES[0], LINES[2]]
    assert "L05" not in {ln.track_id for ln in plan.lines}
