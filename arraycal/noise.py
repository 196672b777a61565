"""What the crew knows about its equipment: noise figures and the 1-sigma of systematic errors.

Read from the optional ``[noise]`` table of pass.toml (an extension of the file contract; every
key optional). The defaults are the low grade of the paper's Tables 1 and 2, the 1 % accuracy of
the coil current source, and a loose 1 s on the clock offset: conservative figures for equipment
nobody described.

=============================  =======  ===================================================
key                            default  meaning
=============================  =======  ===================================================
nav_position_m                 (0.05)   navigation position noise, 1-sigma per axis
nav_heading_deg                (0.5)    navigation heading noise, 1-sigma
nav_attitude_deg               (0.5)    navigation pitch and roll noise, 1-sigma
nav_heading_bias_deg           0.5      prior 1-sigma of the constant heading bias
nav_attitude_bias_deg          0.1      prior 1-sigma of the constant pitch and roll biases
sensor_nT                      (none)   seabed sensor noise; estimated from the data if absent
monitor_nT                     0.1      monitor station noise, 1-sigma per axis: the fluctuation
                                        subtracted carries it into every reading's residual
sensor_scale_rel               0.005    prior 1-sigma of each axis's scale-factor error
sensor_orthogonality_deg       0.5      prior 1-sigma of each non-orthogonality angle
moment_rel                     0.01     prior 1-sigma of the coil moment (current source)
time_offset_s                  1.0      prior 1-sigma of the sensor-to-navigation clock offset
sensor_clock_offset_s          1.0      prior 1-sigma of an own clock's offset (a sensor the
                                        layout says logs on its own clock, or a clock group)
sensor_clock_drift_ppm         50.0     prior 1-sigma of an own clock's drift (ppm: 1e-6 s/s)
=============================  =======  ===================================================

Navigation noise that pass.toml does not give (``nav_position_m`` absent, or both attitude keys)
is estimated by the solver from the residuals (``arraycal.weighting``): the figures in brackets,
scaled by a factor the data determine, for position and attitude apart; planning uses them as
they are.
"""

from dataclasses import dataclass, fields

import numpy as np

from .checks import number
from .errors import InputError

# assumed where pass.toml does not say, until the residuals tell (``arraycal.weighting``)
ASSUMED_SENSOR_NT = 0.5  # seabed sensor noise, 1-sigma per axis
ASSUMED_NAV = (0.05, 0.5, 0.5)  # navigation position (m), heading and attitude (deg) noise


@dataclass(frozen=True)
class NoiseSpec:
    nav_position_m: float | None = None
    nav_heading_deg: float | None = None
    nav_attitude_deg: float | None = None
    nav_heading_bias_deg: float = 0.5
    nav_attitude_bias_deg: float = 0.1
    sensor_nT: float | None = None
    monitor_nT: float = 0.1
    sensor_scale_rel: float = 0.005
    sensor_orthogonality_deg: float = 0.5
    moment_rel: float = 0.01
    time_offset_s: float = 1.0
    sensor_clock_offset_s: float = 1.0
    sensor_clock_drift_ppm: float = 50.0

    @classmethod
    def from_table(cls, table, path=None):
        """From pass.toml's ``[noise]`` table; unknown keys and negative values are errors.

        A prior 1-sigma of 0 holds that error at zero (it is not estimated).
        """
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(table) - known)
        if unknown:
            raise InputError(f"[noise] unknown key(s) {unknown}", path)
        return cls(
            **{
                k: number(v, f"[noise] {k}", path, expect="a number >= 0", allowed=lambda v: v >= 0)
                for k, v in table.items()
            }
        )

    def to_table(self):
        return {
            f.name: getattr(self, f.name) for f in fields(self) if getattr(self, f.name) is not None
        }

    def nav_variance(self):
        """Variance (6,) of the navigation noise, m^2 and rad^2 (x, y, z, heading, pitch, roll),
        the defaults in brackets above where not given."""
        p0, h0, a0 = ASSUMED_NAV
        p = _or(self.nav_position_m, p0)
        h, a = (
            np.radians(_or(self.nav_heading_deg, h0)),
            np.radians(_or(self.nav_attitude_deg, a0)),
        )
        return np.array([p, p, p, h, a, a]) ** 2

    @property
    def nav_given(self):
        """(position, attitude): whether pass.toml gives each part of the navigation noise."""
        return (
            self.nav_position_m is not None,
            self.nav_heading_deg is not None or self.nav_attitude_deg is not None,
        )


def _or(value, default):
    return default if value is None else value


@dataclass(frozen=True)
class TransferPrior:
    """What pass.toml's ``[monitor]`` says of how the monitor's fluctuation reaches the array
    (every key optional): the monitor records ``gain`` times the array's fluctuation, ``lag_s``
    seconds earlier; ``gain_sigma`` and ``lag_sigma_s`` the priors' 1-sigma (0 holds a value)."""

    lag_s: float = 0.0
    lag_sigma_s: float = 10.0
    gain: float = 1.0
    gain_sigma: float = 0.5

    @classmethod
    def from_table(cls, table, path=None):
        """From ``[monitor]`` (its other keys are the reader's); bad numbers are errors."""
        checks = {
            "lag_s": ("a number", lambda v: True),
            "lag_sigma_s": ("a number >= 0", lambda v: v >= 0),
            "gain": ("a number > 0", lambda v: v > 0),
            "gain_sigma": ("a number >= 0", lambda v: v >= 0),
        }
        return cls(
            **{
                k: number(table[k], f"[monitor] {k}", path, expect=e, allowed=ok)
                for k, (e, ok) in checks.items()
                if k in table
            }
        )
