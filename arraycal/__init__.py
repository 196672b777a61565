"""arraycal: position and attitude calibration of seabed magnetometer arrays with a towed coil."""

__version__ = "0.1.0"
