"""arraycal study and the Dask engine: the same study whatever runs it (synchronous, one
worker, two workers, a worker killed mid-study), a failed solve counted as a miss with its
reason, an interrupted study leaving no study.json, the aggregation against independent
computations, and Table 4 on the engine equal to a serial loop."""

import json
import os
import signal
import time

import numpy as np
import pytest
from scipy.stats import binomtest

from arraycal import study as study_mod
from arraycal.api import plan_to_dir
from arraycal.data import Layout
from arraycal.engine import Engine
from arraycal.errors import InputError
from arraycal.io.passdir import write_layout
from arraycal.io.studyfile import read_plan_dir
from arraycal.reproduce import default_methods, reproduce, run_one
from arraycal.scenario import load_scenario
from arraycal.simulate import array_around, nominal_layout
from arraycal.study import (
    RunResult,
    run_once,
    study_spec,
    study_to_dir,
    summarise,
    wilson_interval,
)

from .conftest import PAPER
from .test_cli import run

RUNS = 6

SCENARIO = f"""format = "arraycal-scenario/1"
base = "{PAPER}"
name = "four"
default_config = "H-H(5)"

[layout]
error_h_m = 1.0
error_z_m = 0.5
sigma_h_m = 1.0
sigma_z_m = 0.5
attitude_known = false
"""
SENSORS = [("B1", -15, -10, -20, 30), ("B2", 15, -10, -22, 120), ("B3", -15, 10, -24, 200)]
SENSORS += [("B4", 15, 10, -21, 300)]

PLAN = """format = "arraycal-plan/1"
[target]
position_m = 0.05
attitude_deg = 0.2
[noise]
grade = "high"
[area]
boundary = [[-60, -60], [60, -60], [60, 60], [-60, 60]]
"""


@pytest.fixture(scope="module")
def planned(tmp_path_factory):
    """A four-sensor array, its nominal layout and its initial plan (two lines)."""
    d = tmp_path_factory.mktemp("study")
    text = SCENARIO + "".join(
        f'\n[[sensors]]\nid = "{i}"\nx_m = {x}.0\ny_m = {y}.0\nz_m = {z}.0\nheading_deg = {h}.0\n'
        for i, x, y, z, h in SENSORS
    )
    (d / "four.toml").write_text(text)
    (d / "plan.toml").write_text(PLAN)
    write_layout(nominal_layout(load_scenario(d / "four.toml")), d / "layout.csv", ["test"])
    plan_to_dir(d / "layout.csv", d / "plan", config_path=d / "plan.toml")
    return d


@pytest.fixture(scope="module")
def cluster():
    """A two-worker local Dask cluster, shared by the tests that reach it by its address."""
    with Engine(workers=2) as engine:
        yield engine


def _study(planned, out, **kw):
    study_to_dir(planned / "plan", planned / "four.toml", out, runs=RUNS, seed=7, **kw)
    return (out / "study.json").read_text()


def test_the_same_study_whatever_runs_it(planned, cluster, tmp_path):
    sync = _study(planned, tmp_path / "sync", scheduler="sync")
    one = _study(planned, tmp_path / "one", workers=1)
    two = _study(planned, tmp_path / "two", scheduler=cluster.scheduler_address)
    assert sync == one == two
    doc = json.loads(sync)
    assert doc["runs"] == RUNS and len(doc["sensors"]) == 4
    assert doc["predicted"]["all_meet"] and not doc["missed_runs"]
    p = doc["p_all_meet"]
    assert 0.0 <= p <= 1.0 and doc["p_all_meet_interval"][0] <= p <= doc["p_all_meet_interval"][1]
    for s in doc["sensors"]:  # a four-sensor plan with margin: its predictions borne out
        assert s["solved_runs"] == RUNS and 0.4 < s["ratio_position"] < 2.5, s
    assert (tmp_path / "two" / "study.csv").is_file() and (tmp_path / "two" / "study.png").is_file()


def test_a_worker_killed_mid_study_changes_nothing(planned, cluster, tmp_path):
    reference = _study(planned, tmp_path / "ref", scheduler="sync")
    before = cluster.worker_pids()
    killed = []

    def kill_one(done, total):
        """After the first run, kill a worker that has a run in hand."""
        if done == 1:
            busy = [w for w, keys in cluster.client.processing().items() if keys]
            pid = cluster.client.run(os.getpid, workers=busy[:1])
            killed.extend(pid.values())
            os.kill(killed[0], signal.SIGKILL)

    address = cluster.scheduler_address
    again = _study(planned, tmp_path / "kill", scheduler=address, progress=kill_one)
    assert killed and again == reference
    for _ in range(100):  # the nanny starts a new worker in the dead one's place
        after = cluster.worker_pids()
        if len(after) == 2:
            break
        time.sleep(0.1)
    assert killed[0] in before and killed[0] not in after


def test_a_failed_solve_is_a_miss_with_its_reason(planned, monkeypatch):
    spec = study_spec(read_plan_dir(planned / "plan"), load_scenario(planned / "four.toml"))

    def broken(*args, **kwargs):
        raise RuntimeError("IPOPT went away")

    monkeypatch.setattr(study_mod, "solve_passes", broken)
    r = run_once(spec, 3)
    assert r.index == 3 and "RuntimeError: IPOPT went away" in r.reason
    assert list(r.status) == ["failed"] * 4 and not r.meets.any()
    result = summarise(spec, [r], read_plan_dir(planned / "plan").predicted)
    assert result.p_all_meet == 0.0 and result.missed_runs == [(3, r.reason)]


def test_an_interrupted_study_leaves_no_study_json(planned, tmp_path):
    out = tmp_path / "st"
    out.mkdir()
    (out / "study.json").write_text("{}")  # from an earlier study: it must not survive

    def interrupt(done, total):
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        study_to_dir(
            planned / "plan", planned / "four.toml", out, runs=3, scheduler="sync",
            progress=interrupt,
        )  # fmt: skip
    assert not (out / "study.json").exists()


def _result(index, errors, sigmas, status, meets):
    k = len(status)
    return RunResult(
        index,
        "",
        "Solve_Succeeded",
        np.array(status, dtype=object),
        np.array(errors, float),
        np.array(sigmas, float),
        np.full(k, 0.1),
        np.full(k, 6.0),
        np.array(meets, bool),
    )


def test_summarise_against_hand_computation(planned):
    spec = study_spec(read_plan_dir(planned / "plan"), load_scenario(planned / "four.toml"))
    ids = spec.layout.ids
    predicted = {sid: (0.02, 0.1, k != 3) for k, sid in enumerate(ids)}
    e = np.zeros((4, 6))
    runs = []
    for k, (dx, meets) in enumerate([(0.01, [1, 1, 1, 0]), (0.03, [1, 1, 1, 1]), (0.02, [0] * 4)]):
        ek = e.copy()
        ek[:, 0], ek[:, 3] = dx, np.radians(0.1 * (k + 1))
        status = ["ok"] * 4 if k < 2 else ["ok", "ok", "ok", "failed"]
        if k == 2:
            ek[3] = np.nan
        runs.append(_result(k, ek, [0.02] * 4, status, meets))
    r = summarise(spec, runs, predicted)
    assert r.p_all_meet == pytest.approx(1 / 3)
    assert r.p_predicted_meet == pytest.approx(2 / 3) and r.predicted_meeting == 3
    s0, s3 = r.sensors[0], r.sensors[3]
    assert s0.spread_position_m == pytest.approx(np.sqrt((0.01**2 + 0.03**2 + 0.02**2) / 3))
    assert s0.ratio_position == pytest.approx(s0.spread_position_m / 0.02)
    assert s0.spread_attitude_deg == pytest.approx(np.sqrt((0.01 + 0.04 + 0.09) / 3))
    assert s3.solved_runs == 2 and s3.status_counts == {"failed": 1, "ok": 2}
    assert s3.spread_position_m == pytest.approx(np.sqrt((0.01**2 + 0.03**2) / 2))
    assert s3.p_meet == pytest.approx(1 / 3) and r.most_likely_to_miss(1)[0].sensor_id == ids[3]


@pytest.mark.parametrize("k,n", [(0, 10), (3, 10), (10, 10), (80, 100), (199, 200)])
def test_wilson_interval_against_scipy(k, n):
    ci = binomtest(k, n).proportion_ci(0.95, method="wilson")
    lo, hi = wilson_interval(k, n)
    assert (lo, hi) == pytest.approx((ci.low, ci.high), abs=1e-12) and lo <= k / n <= hi


def test_the_true_array_drawn_around_the_layout():
    k = 4000
    pose = np.tile([10.0, -5.0, -30.0, np.nan, np.nan, np.nan], (k, 1))
    pose[0, 3:] = [0.1, 0.2, 0.3]  # a sensor whose attitude the layout knows keeps it
    layout = Layout([f"S{i}" for i in range(k)], pose, np.tile([2.0, 0.5], (k, 1)))
    att = np.full((k, 3), 0.7)
    drawn = array_around(layout, att, np.random.default_rng(1))
    assert np.allclose(drawn[:, :3].mean(axis=0), [10.0, -5.0, -30.0], atol=0.1)
    assert np.allclose(drawn[:, :3].std(axis=0), [2.0, 2.0, 0.5], rtol=0.05)
    assert np.allclose(drawn[0, 3:], [0.1, 0.2, 0.3]) and np.all(drawn[1:, 3:] == 0.7)
    with pytest.raises(ValueError):
        array_around(Layout(["a"], pose[:1], np.full((1, 2), np.nan)), att[:1], None)


def test_reproduce_on_the_engine_equals_a_serial_loop(cluster):
    configs, runs, seed = ["H-H(5)", "L-L(5)"], 2, 4
    got = reproduce(PAPER, runs, seed, scheduler=cluster.scheduler_address, configs=configs)
    scenario = load_scenario(PAPER)
    methods = default_methods(scenario)
    for name in configs:
        serial = [run_one(scenario, name, seed * 100_000 + k, methods) for k in range(runs)]
        for m in methods:
            r = next(r for r in got if r.name == name and r.method == m)
            assert r.e_s.tolist() == [s[m][0] for s in serial]
            assert r.e_o.tolist() == [s[m][1] for s in serial]
            assert np.array_equal(r.nees, [s[m][3] for s in serial], equal_nan=True)


def test_study_command(planned, tmp_path):
    out = tmp_path / "cli"
    r = run(
        "study", planned / "plan", "--scenario", planned / "four.toml", "--runs", "2",
        "--out", out, "--scheduler", "sync", "--fixed-array",
    )  # fmt: skip
    assert r.returncode == 0, r.stderr
    assert "every sensor met" in r.stdout and "sensors most likely to miss" in r.stdout
    assert json.loads((out / "study.json").read_text())["fixed_array"] is True


def test_study_bad_input(planned, tmp_path):
    r = run("study", tmp_path, "--scenario", planned / "four.toml", "--runs", "2", "--out", "x")
    assert r.returncode == 3 and "no plan.json" in r.stderr and "Traceback" not in r.stderr
    r = run("study", planned / "plan", "--scenario", PAPER, "--runs", "1", "--out", tmp_path)
    assert r.returncode == 3 and "has no sensor(s)" in r.stderr
    r = run(
        "study", planned / "plan", "--scenario", PAPER, "--runs", "1", "--out", tmp_path,
        "--workers", "2", "--scheduler", "sync",
    )  # fmt: skip
    assert r.returncode == 2 and "not with --scheduler" in r.stderr
    layout = tmp_path / "bare.csv"
    lay = load_scenario(planned / "four.toml")
    write_layout(Layout(lay.sensor_ids, lay.sensor_pose, np.full((4, 2), np.nan)), layout, [])
    with pytest.raises(InputError, match="--fixed-array"):
        study_to_dir(
            planned / "plan", planned / "four.toml", tmp_path / "b", runs=1, layout_path=layout,
            scheduler="sync",
        )  # fmt: skip


def test_the_nees_limit_is_the_chi_square_point():
    from scipy.stats import chi2

    assert study_mod.NEES_LIMIT == pytest.approx(chi2.ppf(0.9999, 6), abs=1e-4)


def _worker_env():
    return {k: os.environ.get(k) for k in ("OMP_NUM_THREADS", "MALLOC_TRIM_THRESHOLD_")}


def test_the_workers_threads_and_this_process_left_as_it_was(cluster):
    """Each worker's kernels on cores // workers threads, glibc's adaptive trimming left on;
    the nanny's settings not left in this process's environment."""
    from arraycal.kernels import available_cores

    want = {"OMP_NUM_THREADS": str(max(1, available_cores() // 2)), "MALLOC_TRIM_THRESHOLD_": None}
    assert list(cluster.client.run(_worker_env).values()) == [want, want]
    before = dict(os.environ)
    with Engine(workers=1, threads_per_worker=3) as one:
        assert list(one.client.run(_worker_env).values())[0]["OMP_NUM_THREADS"] == "3"
        assert dict(os.environ) == before
    assert dict(os.environ) == before
