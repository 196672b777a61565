"""Will this plan work? A Monte Carlo study of a survey plan (``arraycal study``).

The plan's prediction is a bound at the nominal layout. A study sails the plan many times, each
run with every error source of the scenario drawn anew (its equipment, motion and fluctuation,
the sensors' axis errors, the coil's moment, the navigation biases) and the true array drawn
around the nominal layout within its sigmas (or held at the scenario's sensors with
``fixed_array``), solves each run as a crew would (``solve_passes`` from the layout, judged
against the plan's target), and counts.

A sensor **meets** the target in a run when it is solved (status ``ok`` or ``weak``), its
reported 1-sigma is within the target (3-D position sigma, largest attitude sigma) and its true
error is one its covariance allows (NEES below the chi-square(6) 99.99 % point, 27.86: a wrong
minimum or a covariance far too small is caught; an honest estimate is refused once in 10,000
runs): an accuracy claimed and borne out by the truth. ``p_all_meet`` is the fraction of runs
in which every sensor meets it, with its Wilson score interval.

Per sensor: ``p_meet``; the spread (the RMS over solved runs of the 3-D position error, and the
largest of the three attitude angles' RMS errors, deg) against the plan's predicted sigma (the
same measures; ratio 1 when the prediction is right); the mean reported sigmas; the mean NEES
(normalised estimation error squared of the 6-D pose; 6 for an honest covariance).

Each run is a pure function of (plan, scenario, seed, run index) (``run_once``): run k draws
from ``numpy.random.SeedSequence([seed, k])``, so the study does not depend on how many workers
ran it or in which order (``arraycal.engine``).
"""

import dataclasses
import functools
import warnings
from collections import Counter
from pathlib import Path

import numpy as np

from .api import solve_passes
from .arrays import line_pass
from .data import Layout
from .engine import Engine
from .errors import InputError
from .frames import angle_diff_deg
from .io.atomic import prepare_output_dir
from .io.solution import file_digest
from .io.studyfile import read_plan_dir, write_study_csv, write_study_json
from .kernels import blas_single_threaded
from .scenario import Scenario, load_scenario, pass_plan
from .settings import SolveSettings, Target
from .simulate import array_around, simulate

CONFIDENCE = 0.95
NEES_LIMIT = 27.8563  # chi-square(6) 99.99 % point: scipy.stats.chi2.ppf(0.9999, 6)
_Z = 1.959963984540054  # the standard normal's 97.5 % point
SOLVED = ("ok", "weak")


def wilson_interval(successes, trials, z=_Z):
    """Wilson score interval (low, high) of a binomial proportion; (0, 1) for no trials."""
    if trials == 0:
        return (0.0, 1.0)
    p, n = successes / trials, trials
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z * np.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / (1 + z * z / n)
    # clipped so that it holds p to the last bit (at p = 1 the sum may round just below 1)
    return (float(min(p, max(0.0, centre - half))), float(max(p, min(1.0, centre + half))))


@dataclasses.dataclass(frozen=True)
class StudySpec:
    """What every run shares (sent once to the workers): the scenario sailing the plan's lines,
    the configuration's name, the nominal ``layout``, the scenario's sensors (poses (K, 6) m/rad
    in the layout's order), whether the array is fixed at them, the solve settings and the
    seed."""

    scenario: Scenario
    config: str
    layout: Layout
    scenario_pose: np.ndarray
    fixed_array: bool
    settings: SolveSettings
    seed: int


@dataclasses.dataclass
class RunResult:
    """One run, per sensor in the layout's order: signed pose error (K, 6) m/rad (NaN where not
    solved), reported sigmas, status, NEES and whether it met the target; ``reason`` why the run
    as a whole is a miss ('' if it was solved); the warnings it raised."""

    index: int
    reason: str
    solver_status: str
    status: np.ndarray
    error: np.ndarray
    sigma_position_m: np.ndarray
    sigma_attitude_deg: np.ndarray
    nees: np.ndarray
    meets: np.ndarray
    warnings: tuple = ()

    @classmethod
    def miss(cls, index, sensors, reason, caught=()):
        """A run that gave no solution: every sensor ``failed``."""
        nan = np.full(sensors, np.nan)
        return cls(
            index,
            reason,
            "failed",
            np.full(sensors, "failed", dtype=object),
            np.full((sensors, 6), np.nan),
            nan,
            nan.copy(),
            nan.copy(),
            np.zeros(sensors, bool),
            tuple(caught),
        )


def study_spec(plan, scenario, *, config=None, seed=0, fixed_array=False):
    """The ``StudySpec`` of a ``PlanDir`` (``arraycal.io.studyfile``) and a ``Scenario``."""
    layout = plan.layout
    index = {sid: k for k, sid in enumerate(scenario.sensor_ids)}
    absent = [sid for sid in layout.ids if sid not in index]
    if absent:
        raise InputError(f"the scenario has no sensor(s) {absent} of the layout", scenario.path)
    if not fixed_array and not np.all(np.isfinite(layout.sigma_hz_m)):
        raise InputError(
            "the layout gives no sigma_h_m / sigma_z_m for every sensor, so the true array "
            "cannot be drawn around it; give them or use --fixed-array",
            plan.layout_path,
        )
    if seed < 0:
        raise InputError(f"the seed must not be negative, got {seed}")
    table = line_pass("pass1", [ln.xy for ln in plan.lines], plan.speeds, off_s=plan.background_s)
    sailed = dataclasses.replace(scenario, passes=[pass_plan(table, plan.path / "plan.csv")])
    t = plan.target
    return StudySpec(
        scenario=sailed,
        config=scenario.config(config).name,
        layout=layout,
        scenario_pose=scenario.sensor_pose[[index[sid] for sid in layout.ids]],
        fixed_array=fixed_array,
        settings=SolveSettings(
            start="layout", target_position_m=t.position_m, target_attitude_deg=t.attitude_deg
        ),
        seed=int(seed),
    )


def run_once(spec, index):
    """Run ``index`` of the study: draw, simulate, solve, compare with the truth. A solve that
    raises is a miss with its reason."""
    k = len(spec.layout.ids)
    array_seq, pass_seq = np.random.SeedSequence([spec.seed, index]).spawn(2)
    if spec.fixed_array:
        pose = spec.scenario_pose
    else:
        rng = np.random.default_rng(array_seq)
        pose = array_around(spec.layout, spec.scenario_pose[:, 3:], rng)
    ids = list(spec.layout.ids)
    scenario = dataclasses.replace(spec.scenario, sensor_ids=ids, sensor_pose=pose)
    with warnings.catch_warnings(record=True) as caught, blas_single_threaded():
        warnings.simplefilter("always")
        passes, _, _ = simulate(scenario, spec.config, int(pass_seq.generate_state(1)[0]))
        try:
            sol = solve_passes(passes, spec.settings, spec.layout)
        except Exception as err:  # counted, with its reason: the study goes on
            why = f"the solve failed: {type(err).__name__}: {err}"
            return RunResult.miss(index, k, why, _messages(caught))
    return _compare(index, sol, pose, spec, caught=_messages(caught))


def _messages(caught):
    return tuple(sorted({str(w.message) for w in caught}))


def _compare(index, sol, pose, spec, *, caught):
    k, by_id = len(pose), sol.by_id()
    error = np.full((k, 6), np.nan)
    sp, sa, nees = np.full(k, np.nan), np.full(k, np.nan), np.full(k, np.nan)
    status = np.full(k, "failed", dtype=object)
    for i, sid in enumerate(spec.layout.ids):
        s = by_id.get(sid)
        if s is None:
            continue
        status[i] = s.status
        if s.status not in SOLVED:
            continue
        da = angle_diff_deg(np.degrees(s.pose[3:]), np.degrees(pose[i, 3:]))
        error[i] = np.concatenate([s.pose[:3] - pose[i, :3], np.radians(da)])
        sp[i], sa[i] = s.sigma_position_m, s.sigma_attitude_deg
        try:
            nees[i] = error[i] @ np.linalg.solve(s.cov, error[i])
        except np.linalg.LinAlgError:
            pass
    with np.errstate(invalid="ignore"):
        honest = nees <= NEES_LIMIT
    meets = np.isin(status, SOLVED) & spec.settings.target.meets(sp, sa) & honest
    reason = "" if sol.converged else f"the solver ended with {sol.return_status}"
    return RunResult(index, reason, sol.return_status, status, error, sp, sa, nees, meets, caught)


@dataclasses.dataclass(frozen=True)
class SensorStudy:
    """One sensor over the study (see the module docstring for the measures)."""

    sensor_id: str
    predicted_sigma_position_m: float
    predicted_sigma_attitude_deg: float
    predicted_meets: bool
    p_meet: float
    p_meet_interval: tuple
    solved_runs: int
    spread_position_m: float
    spread_attitude_deg: float
    ratio_position: float
    ratio_attitude: float
    mean_sigma_position_m: float
    mean_sigma_attitude_deg: float
    mean_nees: float
    status_counts: dict


@dataclasses.dataclass(frozen=True)
class StudyResult:
    """What a study found: ``p_all_meet`` and its interval, the same over the sensors the plan
    predicts to meet the target (``p_predicted_meet``; None if it predicts none), every
    sensor's ``SensorStudy``, the runs that were misses as a whole ``[(run, reason)]`` and the
    warnings ``[(message, runs)]``."""

    runs: int
    seed: int
    fixed_array: bool
    target: Target
    p_all_meet: float
    p_all_meet_interval: tuple
    predicted_meeting: int
    p_predicted_meet: float | None
    p_predicted_meet_interval: tuple | None
    sensors: list
    missed_runs: list
    warnings: list
    confidence: float = CONFIDENCE
    meets_definition: str = (
        "solved, its reported 1-sigma within the target and its NEES (6-D) below the "
        "chi-square(6) 99.99 % point (27.86)"
    )

    def most_likely_to_miss(self, n=10):
        """The ``n`` sensors of lowest ``p_meet`` (then largest spread ratio)."""
        order = sorted(self.sensors, key=lambda s: (s.p_meet, -np.nan_to_num(s.ratio_position)))
        return order[:n]


def summarise(spec, results, predicted):
    """The ``StudyResult`` of the runs' ``RunResult`` (in run order) against the plan's
    ``predicted`` {id: (sigma_position_m, sigma_attitude_deg, meets)}."""
    n = len(results)
    meets = np.array([r.meets for r in results], bool).reshape(n, -1)
    status = np.array([r.status for r in results], dtype=object).reshape(n, -1)
    error = np.array([r.error for r in results]).reshape(n, -1, 6)
    sp = np.array([r.sigma_position_m for r in results]).reshape(n, -1)
    sa = np.array([r.sigma_attitude_deg for r in results]).reshape(n, -1)
    nees = np.array([r.nees for r in results]).reshape(n, -1)
    pred = np.array([predicted[sid][2] for sid in spec.layout.ids], bool)
    sensors = []
    for i, sid in enumerate(spec.layout.ids):
        ok = np.isin(status[:, i], SOLVED)
        ps, pa, pm = predicted[sid]
        e = error[ok, i]
        spread_p = _rms(np.linalg.norm(e[:, :3], axis=1)) if ok.any() else np.nan
        spread_a = float(np.degrees(max(_rms(e[:, j]) for j in (3, 4, 5)))) if ok.any() else np.nan
        hits = int(meets[:, i].sum())
        sensors.append(
            SensorStudy(
                sensor_id=sid,
                predicted_sigma_position_m=ps,
                predicted_sigma_attitude_deg=pa,
                predicted_meets=pm,
                p_meet=hits / n if n else np.nan,
                p_meet_interval=wilson_interval(hits, n),
                solved_runs=int(ok.sum()),
                spread_position_m=spread_p,
                spread_attitude_deg=spread_a,
                ratio_position=spread_p / ps if ps > 0 else np.nan,
                ratio_attitude=spread_a / pa if pa > 0 else np.nan,
                mean_sigma_position_m=_mean(sp[ok, i]),
                mean_sigma_attitude_deg=_mean(sa[ok, i]),
                mean_nees=_mean(nees[ok, i]),
                status_counts=dict(sorted(Counter(status[:, i]).items())),
            )
        )
    all_meet = int(meets.all(axis=1).sum())
    pred_meet = int(meets[:, pred].all(axis=1).sum()) if pred.any() else None
    seen = Counter(m for r in results for m in r.warnings)
    return StudyResult(
        runs=n,
        seed=spec.seed,
        fixed_array=spec.fixed_array,
        target=spec.settings.target,
        p_all_meet=all_meet / n if n else np.nan,
        p_all_meet_interval=wilson_interval(all_meet, n),
        predicted_meeting=int(pred.sum()),
        p_predicted_meet=None if pred_meet is None else pred_meet / n,
        p_predicted_meet_interval=None if pred_meet is None else wilson_interval(pred_meet, n),
        sensors=sensors,
        missed_runs=[(r.index, r.reason) for r in results if r.reason],
        warnings=sorted(seen.items(), key=lambda kv: (-kv[1], kv[0]))[:20],
    )


def _rms(x):
    return float(np.sqrt(np.mean(np.square(x)))) if len(x) else np.nan


def _mean(x):
    x = x[np.isfinite(x)]
    return float(x.mean()) if x.size else np.nan


def run_study(spec, runs, *, engine, progress=None):
    """The ``RunResult`` of runs 0 .. ``runs`` - 1 on an ``Engine``, in run order."""
    lost = functools.partial(_lost, len(spec.layout.ids))
    return engine.map(run_once, range(runs), shared=spec, progress=progress, lost=lost)


def _lost(sensors, index, reason):
    return RunResult.miss(index, sensors, reason)


def study_to_dir(
    plan_dir,
    scenario_path,
    out,
    *,
    runs,
    seed=0,
    config=None,
    fixed_array=False,
    layout_path=None,
    workers=None,
    scheduler=None,
    progress=None,
):
    """Study the plan in ``plan_dir`` (an ``arraycal plan`` output) sailed in the scenario:
    ``runs`` runs on an ``Engine(workers=..., scheduler=...)``. Writes study.csv, study.png and
    study.json (last, and only once every run is in: an interrupted study leaves none) into
    ``out``; ``progress(done, total)`` hears of each run. Returns the ``StudyResult``."""
    if runs < 1:
        raise InputError(f"--runs must be at least 1, got {runs}")
    plan = read_plan_dir(plan_dir, layout_path)
    if plan.kind != "initial":
        raise InputError(
            f"a study sails one plan from the nominal layout; this is a {plan.kind} plan, "
            "whose prediction rests on passes sailed before it",
            Path(plan_dir) / "plan.json",
        )
    scenario = load_scenario(scenario_path)
    spec = study_spec(plan, scenario, config=config, seed=seed, fixed_array=fixed_array)
    out = prepare_output_dir(out, [plan_dir, scenario_path, plan.layout_path])
    (out / "study.json").unlink(missing_ok=True)
    with Engine(workers=workers, scheduler=scheduler) as engine:
        results = run_study(spec, runs, engine=engine, progress=progress)
    result = summarise(spec, results, plan.predicted)
    inputs = {
        "plan": str(plan_dir),
        "layout": str(plan.layout_path),
        "scenario": str(scenario_path),
        "config": spec.config,
        "files": {**plan.digests, str(scenario_path): file_digest(scenario_path)},
    }
    from .plots import save_figure, study_figure

    note = [f"arraycal study of {plan_dir} in {Path(scenario_path).name}, {runs} runs, seed {seed}"]
    write_study_csv(result, out / "study.csv", note)
    save_figure(study_figure(result), out / "study.png")
    write_study_json(result, out / "study.json", inputs)
    return result
