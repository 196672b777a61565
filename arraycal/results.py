"""What the estimator and the planner return: typed results with their covariance, status and
diagnostics. Turned into files only in ``arraycal.io``.

Units inside: metres and radians for poses and their covariances, nanotesla for fields; a
``SharedParameter`` carries its own unit (it is reported as it is written).
"""

from dataclasses import dataclass, field

import numpy as np

from .settings import PlanSettings, SolveSettings, Survey

GOOD_STATUS = ("Solve_Succeeded", "Solved_To_Acceptable_Level")


@dataclass(frozen=True)
class SharedParameter:
    """A parameter shared between sensors (the coil moment scale, a pass's navigation biases and
    clock offset): the estimate, its 1-sigma and its prior's, in ``unit``, and whether the data
    determined it (its sigma well inside the prior's). Not ``estimated``: held at zero."""

    unit: str
    estimated: bool
    value: float = 0.0
    sigma: float = np.nan
    prior_sigma: float = np.nan
    determined: bool = True
    applied_by_reinterpolation: float | None = None  # clock offsets: the part applied as such
    at_bound: bool = False  # the estimate sits at its bound: the data asked for more

    @property
    def note(self):
        if self.at_bound:
            return "at its bound: the data ask for more; the fits that share it are misfit"
        if self.estimated and not self.determined:
            return "not determined by the data: the estimate is the prior's"
        return ""


@dataclass(frozen=True)
class NavigationNoise:
    """The navigation noise (1-sigma) a pass's weights used, and where each part came from."""

    position_m: float
    heading_deg: float
    attitude_deg: float
    position_estimated: bool
    attitude_estimated: bool


@dataclass(frozen=True)
class PassParameters:
    """One pass's shared unknowns: navigation attitude biases (deg) and clock offset (s)."""

    pass_name: str
    heading_bias: SharedParameter
    pitch_bias: SharedParameter
    roll_bias: SharedParameter
    time_offset: SharedParameter
    navigation_noise: NavigationNoise | None = None
    fluctuation: object = None  # fluctuation.PassFluctuation: backgrounds, monitor transfer

    @property
    def parameters(self):
        return (self.heading_bias, self.pitch_bias, self.roll_bias, self.time_offset)


@dataclass(frozen=True)
class ClockParameters:
    """An own clock's unknowns in one pass (a sensor logging on its own clock, or a group of
    sensors sharing one): navigation time = lag-corrected sensor time t + ``offset`` (s) +
    ``drift`` (ppm) 1e-6 (t - ``reference_time_s``); ``span_s`` the largest |t - reference| of
    its fitted samples."""

    clock: str
    pass_name: str
    sensors: tuple
    reference_time_s: float
    span_s: float
    offset: SharedParameter
    drift: SharedParameter


@dataclass
class Fit:
    """The samples a sensor was fitted to in one pass: ``time_s`` (n,), the measured reading
    less its background and the model's, ``measured_nT`` and ``modelled_nT`` (n, 3), sensor
    axes."""

    pass_name: str
    time_s: np.ndarray
    measured_nT: np.ndarray
    modelled_nT: np.ndarray


@dataclass
class SensorResult:
    """Estimate for one sensor: pose (6,) m/rad, covariance (6, 6) m/rad (NaN if unobservable),
    self-calibration (6,) = scale (3, relative) and non-orthogonality (3, rad) with its sigma."""

    sensor_id: str
    pose: np.ndarray
    cov: np.ndarray
    rms_nT: float = np.nan
    samples: int = 0
    status: str = "ok"
    note: str = ""
    passes: list = field(default_factory=list)
    calibration: np.ndarray = field(default_factory=lambda: np.zeros(6))
    calibration_sigma: np.ndarray = field(default_factory=lambda: np.full(6, np.nan))
    noise_nT: float = np.nan
    downweighted: int = 0
    chi2_per_dof: float = np.nan
    alternatives: list = field(default_factory=list)  # [(pose (6,), delta chi-square)]
    fits: list = field(default_factory=list)  # Fit per pass
    fit: object = None  # gates.FitCheck: the goodness-of-fit gates' verdict (method full)
    movement: object = None  # moved.Movement: the test of a pose change between passes
    pass_poses: list = field(default_factory=list)  # moved: [(pass, pose, cov, status)]
    backgrounds: list = field(default_factory=list)  # [(pass, fluctuation.Drift)]

    @property
    def sigma(self):
        """1-sigma (6,) in m and rad."""
        return np.sqrt(np.diag(self.cov))

    @property
    def sigma_position_m(self):
        """3-D position sigma: square root of the trace of the position covariance."""
        return float(np.sqrt(np.trace(self.cov[:3, :3])))

    @property
    def sigma_attitude_deg(self):
        """The largest attitude sigma (deg)."""
        return float(np.degrees(self.sigma[3:]).max())


@dataclass
class Solution:
    """Every sensor's result, the solver's status, and the shared parameters."""

    sensors: list
    return_status: str
    iterations: int
    settings: SolveSettings
    moment_scale: SharedParameter | None = None
    passes: list = field(default_factory=list)  # PassParameters per pass
    irls_iterations: int = 0
    clocks: list = field(default_factory=list)  # ClockParameters per own clock and pass

    def by_id(self):
        return {s.sensor_id: s for s in self.sensors}

    def pass_parameters(self, name):
        return next(p for p in self.passes if p.pass_name == name)

    @property
    def converged(self):
        return self.return_status in GOOD_STATUS

    @property
    def shared_parameters(self):
        """Every shared parameter, the moment scale first, the own clocks' last."""
        first = [self.moment_scale] if self.moment_scale is not None else []
        clocks = [q for c in self.clocks for q in (c.offset, c.drift)]
        return first + [q for p in self.passes for q in p.parameters] + clocks


@dataclass
class Prediction:
    """Predicted 1-sigma per sensor: ``cov`` (K, 6, 6) m/rad (NaN where nothing is predicted)."""

    sensor_ids: list
    cov: np.ndarray

    @property
    def sigma(self):
        """(K, 6) m and rad."""
        return np.sqrt(np.einsum("kii->ki", self.cov))

    @property
    def sigma_position_m(self):
        return np.sqrt(np.einsum("kii->k", self.cov[:, :3, :3]))

    @property
    def sigma_attitude_deg(self):
        return np.degrees(self.sigma[:, 3:].max(axis=1))

    def meets(self, target):
        """(K,) bool: predicted sigma within the ``Target`` (False where nothing is predicted)."""
        return target.meets(self.sigma_position_m, self.sigma_attitude_deg)


def sailing_time_s(lines, transit_m, survey, settings):
    """Coil-on lines at the survey speed, a turn per line, transits at the transit speed."""
    v_t = settings.transit_speed_mps or survey.speed_mps
    on = sum(line.length_m for line in lines) / survey.speed_mps
    return float(on + settings.turn_s * len(lines) + transit_m / v_t)


def path_length_m(waypoints):
    """Total length (m) of polylines, each (M, 2)."""
    return float(sum(np.sum(np.linalg.norm(np.diff(w, axis=0), axis=1)) for w in waypoints))


@dataclass(frozen=True)
class PlanSummary:
    """Totals and the worst sensor of a plan (what plan.json and the command line report)."""

    kind: str
    lines: int
    coil_on_length_m: float
    transit_length_m: float
    sailing_time_s: float
    target: object  # Target
    sensors: int
    missing_target: dict  # sensor id -> why
    worst_position_sensor: str
    worst_position_sigma_m: float
    worst_attitude_deg: float | None


@dataclass
class Plan:
    """Lines in sailing order, the transits between them and the predicted accuracy."""

    kind: str  # 'initial', 'follow-up' or 'lawnmower'
    lines: list
    transits: list  # waypoints (M, 2) from each line's end to the next line's start
    prediction: Prediction
    survey: Survey
    settings: PlanSettings
    poses: np.ndarray | None = None  # (K, 6) the sensor poses planned for (layout or solve)
    before: Prediction | None = None  # follow-up: the accuracy of the data already gathered
    notes: dict = field(default_factory=dict)  # sensor id -> why it misses the target

    @property
    def coil_on_length_m(self):
        return float(sum(line.length_m for line in self.lines))

    @property
    def transit_length_m(self):
        return path_length_m(self.transits)

    @property
    def sailing_time_s(self):
        return sailing_time_s(self.lines, self.transit_length_m, self.survey, self.settings)

    @property
    def missing(self):
        """Ids of the sensors whose predicted sigma misses the target."""
        ok = self.prediction.meets(self.settings.target)
        return [sid for sid, m in zip(self.prediction.sensor_ids, ok) if not m]

    def summary(self):
        """The plan's ``PlanSummary``."""
        p = self.prediction
        sp, sa = p.sigma_position_m, p.sigma_attitude_deg
        worst = int(np.nanargmax(sp)) if np.isfinite(sp).any() else 0
        return PlanSummary(
            kind=self.kind,
            lines=len(self.lines),
            coil_on_length_m=self.coil_on_length_m,
            transit_length_m=self.transit_length_m,
            sailing_time_s=self.sailing_time_s,
            target=self.settings.target,
            sensors=len(p.sensor_ids),
            missing_target={sid: self.notes.get(sid, "") for sid in self.missing},
            worst_position_sensor=p.sensor_ids[worst],
            worst_position_sigma_m=sp[worst],
            worst_attitude_deg=float(np.nanmax(sa)) if np.isfinite(sa).any() else None,
        )
