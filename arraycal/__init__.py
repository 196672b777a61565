"""arraycal: position and attitude calibration of seabed magnetometer arrays with a towed coil.

The public API is the names in ``__all__`` (each loaded on first use, so ``import arraycal``
stays light); ``README.md``'s "Python API" lists the same names.
"""

import importlib

__version__ = "0.1.0"

_PUBLIC = {
    # the jobs the command line runs: read, compute, write
    "simulate_to_dir": "api",
    "solve_dirs": "api",
    "solve_passes": "api",
    "plan_to_dir": "api",
    "closed_loop": "loop",
    "study_to_dir": "study",
    "watch_pass": "watch",
    # the computation, on the domain types
    "simulate": "simulate",
    "prepare": "prepare",
    "solve": "estimate",
    "line_information": "fisher",
    "predict": "fisher",
    "initial_plan": "plan",
    "followup_plan": "plan",
    # files
    "read_pass": "io.passdir",
    "write_pass": "io.passdir",
    "read_layout": "io.passdir",
    "write_layout": "io.passdir",
    "load_scenario": "scenario",
    # domain types, settings and results
    "Pass": "data",
    "Nav": "data",
    "Series": "data",
    "Layout": "data",
    "CoilGeometry": "model",
    "NoiseSpec": "noise",
    "SolveSettings": "settings",
    "PlanSettings": "settings",
    "Survey": "settings",
    "Target": "settings",
    "Solution": "results",
    "SensorResult": "results",
    "SharedParameter": "results",
    "PassParameters": "results",
    "ClockParameters": "results",
    "Prediction": "results",
    "Plan": "results",
    "InputError": "errors",
}

__all__ = ["__version__", *_PUBLIC]


def __getattr__(name):
    if name in _PUBLIC:
        return getattr(importlib.import_module(f".{_PUBLIC[name]}", __name__), name)
    raise AttributeError(f"module 'arraycal' has no attribute {name!r}")


def __dir__():
    return sorted(__all__)
