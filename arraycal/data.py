"""The domain types every layer shares: a pass, its streams, the nominal array layout.

Readers and writers (``arraycal.io``) build and write these; the estimator, the planner and the
simulator take them. Units inside: metres, radians, seconds, nanotesla; poses are
(x, y, z, heading, pitch, roll) in site ENU (``arraycal.frames``).
"""

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .model import CoilGeometry
from .noise import NoiseSpec, TransferPrior


@dataclass
class Nav:
    """Coil navigation: ``time_s`` (N,), ``pose`` (N, 6) in m and rad, ``current_A`` (N,)."""

    time_s: np.ndarray
    pose: np.ndarray
    current_A: np.ndarray


@dataclass
class Series:
    """A three-axis magnetometer record: ``time_s`` (N,), ``b_nT`` (N, 3); the ``path`` of the
    file it was read from, where errors should name it (a monitor's)."""

    time_s: np.ndarray
    b_nT: np.ndarray
    path: Path | None = None


@dataclass
class Pass:
    """One survey pass: coil, timing, navigation, seabed sensors by id, optional monitor (ENU)."""

    name: str
    coil: CoilGeometry
    nav: Nav
    sensors: dict
    monitor: Series | None = None
    sensor_lag_s: float = 0.0
    site: dict | None = None
    noise: NoiseSpec = field(default_factory=NoiseSpec)
    monitor_prior: TransferPrior = field(default_factory=TransferPrior)
    dead: dict = field(default_factory=dict)  # sensor id -> why its data was left out
    path: Path | None = None
    meta: dict = field(default_factory=dict)


@dataclass
class Layout:
    """Nominal array: ids, pose (K, 6) m and rad (attitude NaN where unknown), sigmas (K, 2) m;
    ``clock`` (K,) the clock each sensor logs on: None for the navigation's (shared), else the
    name of its own clock (its id where it keeps one alone, a group's name where sensors share
    one); None for all where the layout does not say."""

    ids: list
    pose: np.ndarray
    sigma_hz_m: np.ndarray
    path: Path | None = None
    clock: list | None = None

    def index(self):
        return {sid: k for k, sid in enumerate(self.ids)}

    def subset(self, index, ids=None):
        """The layout of rows ``index`` (a list), renamed ``ids`` where given."""
        return Layout(
            list(ids) if ids is not None else [self.ids[k] for k in index],
            self.pose[index],
            self.sigma_hz_m[index],
            self.path,
            None if self.clock is None else [self.clock[k] for k in index],
        )
