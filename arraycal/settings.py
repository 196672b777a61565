"""Settings and targets: every default in one place (the dataclass fields).

``Target`` is the accuracy a sensor must reach, on 1-sigma: the 3-D position sigma (square root
of the trace of the position covariance) and the largest attitude sigma. ``SolveSettings`` tells
the estimator what to estimate and how; ``Survey`` how lines are sailed and with what equipment;
``PlanSettings`` the planners' overheads and search space.
"""

from dataclasses import dataclass, field, replace

import numpy as np

from .model import CoilGeometry
from .noise import NoiseSpec


@dataclass(frozen=True)
class Target:
    """The accuracy target on 1-sigma: 3-D position (m) and largest attitude angle (deg)."""

    position_m: float = 0.05
    attitude_deg: float = 0.2

    def meets(self, sigma_position_m, sigma_attitude_deg):
        """True where both sigmas are within the target (False where a sigma is NaN)."""
        with np.errstate(invalid="ignore"):
            return (np.asarray(sigma_position_m) <= self.position_m) & (
                np.asarray(sigma_attitude_deg) <= self.attitude_deg
            )

    def deficit(self, sigma_position_m, sigma_attitude_deg, unobservable=np.inf):
        """How far the sigmas are from the target: ``max(0, ln(sp / target)) + max(0, ln(sa /
        target))``, zero where the target is met; ``unobservable`` where a sigma is not finite."""
        with np.errstate(invalid="ignore", divide="ignore"):
            d = np.maximum(0.0, np.log(sigma_position_m / self.position_m)) + np.maximum(
                0.0, np.log(sigma_attitude_deg / self.attitude_deg)
            )
        return np.where(np.isfinite(d), d, unobservable)


@dataclass(frozen=True)
class SolveSettings:
    """Settings of ``estimate.solve``. Targets are on 1-sigma (``Target``)."""

    method: str = "full"
    # 'search' (grid + Wahba over the whole survey), 'layout' (the search near each layout
    # position), 'paper' (fixed start below); None: 'layout' where a layout is given, else 'search'
    start: str | None = None
    paper_start: tuple = (0.0, 0.0, -31.0, 0.0, 0.0, 0.0)  # m, deg
    self_calibration: bool = True
    moment_scale: bool = True
    nav_bias: bool = True
    time_offset: bool = True
    nav_weighting: bool = True
    background_offset: bool = True  # estimate each block's background error (nlp docstring)
    robust: bool = True
    huber_threshold: float = 3.5  # on the norm of a sample's whitened 3-vector
    layout_prior: bool = True
    window_depths: float = 2.0  # samples farther than this many depths are left out (0: none)
    irls_iterations: int = 8
    ambiguity_chi2: float = 9.0  # another minimum this close in chi-square makes a sensor weak
    target_position_m: float = Target.position_m
    target_attitude_deg: float = Target.attitude_deg
    max_iter: int = 500
    tol: float = 1e-7
    verbose: bool = False
    min_information: float = 1e-10  # smallest eigenvalue of a normalised information block
    unobservable_position_m: float = 10.0
    unobservable_attitude_deg: float = 30.0
    assume_fixed: bool = False  # one pose for every pass, even where a sensor moved between them
    # backgrounds as functions of time, the monitor's transfer, the array as its own monitor
    # (``arraycal.fluctuation``); off: each background the mean coil-off reading, the monitor
    # subtracted as it is (the paper's)
    fluctuation: bool = True

    @property
    def target(self):
        return Target(self.target_position_m, self.target_attitude_deg)

    def effective(self):
        """The settings with the extras the method does not use switched off."""
        if self.method == "paper":
            return replace(
                self,
                self_calibration=False,
                moment_scale=False,
                nav_bias=False,
                time_offset=False,
                nav_weighting=False,
                background_offset=False,
                robust=False,
                layout_prior=False,
                fluctuation=False,
            )
        return self


# The paper's two equipment grades (Tables 1-2, with the 1 % current source) as noise figures.
GRADES = {
    "low": NoiseSpec(nav_position_m=0.05, nav_heading_deg=0.5, nav_attitude_deg=0.5, sensor_nT=0.5),
    "high": NoiseSpec(
        nav_position_m=0.05,
        nav_heading_deg=0.1,
        nav_attitude_deg=0.1,
        nav_heading_bias_deg=0.1,
        nav_attitude_bias_deg=0.02,
        sensor_nT=0.1,
        sensor_scale_rel=0.001,
        sensor_orthogonality_deg=0.1,
    ),
}


@dataclass(frozen=True)
class Survey:
    """How lines are sailed and what the equipment is: coil, current, noise, speed, rates."""

    coil: CoilGeometry = field(default_factory=CoilGeometry)
    current_A: float = 25.0
    noise: NoiseSpec = GRADES["low"]
    speed_mps: float = 2.0
    sample_hz: float = 5.0
    coil_z_m: float = 0.0
    background_s: float = 20.0  # coil-off record before and after each line

    def background_samples(self, lines):
        """Coil-off samples a pass of ``lines`` lines records (before and after each)."""
        return int((lines + 1) * self.background_s * self.sample_hz)

    @property
    def step_m(self):
        """Distance between samples along a line."""
        return self.speed_mps / self.sample_hz

    @property
    def ampere_turns(self):
        return self.coil.turns * self.current_A


@dataclass(frozen=True)
class PlanSettings:
    """Targets (1-sigma, ``Target``), overheads and the planners' search space."""

    target_position_m: float = Target.position_m
    target_attitude_deg: float = Target.attitude_deg
    turn_s: float = 60.0  # per line: turning and settling, with the coil-off background
    transit_speed_mps: float | None = None  # None: the survey speed
    min_line_m: float = 20.0  # shorter pieces left by clipping are dropped
    offsets_depths: tuple = (0.25, 0.5, 0.75, 1.0, 1.5, 2.0)  # 'stab' families
    spacings_depths: tuple = (0.3, 0.4, 0.5, 0.6, 0.8, 1.0, 1.25, 1.5, 2.0)  # 'uniform' families
    run_in_depths: float = 1.5
    followup_offset_depths: float = 0.4
    followup_reach_depths: float = 0.6  # a follow-up line passes this close to each sensor
    budget_s: float | None = None  # sailing time (s) a plan may take (a weather window)
    max_followup_lines: int = 60

    @property
    def target(self):
        return Target(self.target_position_m, self.target_attitude_deg)
