"""Shared test helpers: scenario variants built from scenarios/paper.toml by code (seeded)."""

import copy
import tomllib
from pathlib import Path

import numpy as np
import pytest

from arraycal.scenario import scenario_from_dict

ROOT = Path(__file__).resolve().parents[1]
PAPER = ROOT / "scenarios" / "paper.toml"


def paper_dict():
    return tomllib.loads(PAPER.read_text())


def scenario(modify=None):
    """The paper's scenario as a dict, changed in place by ``modify(d)``, then parsed."""
    d = copy.deepcopy(paper_dict())
    if modify:
        modify(d)
    return scenario_from_dict(d, PAPER)


def noise_free(d):
    """No error of any kind, sensors sampled as snapshots at the navigation epochs."""
    for grade in d["grades"]["nav"].values():
        for k in grade:
            grade[k] = 0.0
    for grade in d["grades"]["mag"].values():
        for k in grade:
            grade[k] = 0.0
    d["geomagnetic"].update(random_nT=0.0, drift_start_nT=[0.0, 0.0], drift_end_nT=[0.0, 0.0])
    d["monitor"]["noise_nT"] = 0.0
    d["sampling"]["sensor_averaging"] = False
    for p in d["passes"]:
        for leg in p["legs"]:
            if "speed_jitter_mps" in leg:
                leg["speed_jitter_mps"] = 0.0


def noise_only(d):
    """Only random errors: magnetometer and navigation noise, fluctuation seen by the monitor."""
    noise_free(d)
    d["grades"]["mag"]["low"]["noise_nT"] = 0.5
    d["grades"]["nav"]["low"].update(
        position_noise_m=0.05, heading_noise_deg=0.5, attitude_noise_deg=0.5
    )
    d["geomagnetic"]["random_nT"] = 5.0
    d["monitor"]["noise_nT"] = 0.1


@pytest.fixture
def paper():
    return scenario()


def toml_value(v):
    """A TOML value (inline) for the types the property tests draw."""
    if isinstance(v, bool):
        return str(v).lower()
    if isinstance(v, str):
        return f'"{v}"'
    if isinstance(v, list):
        return "[" + ", ".join(toml_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{ " + ", ".join(f"{k} = {toml_value(x)}" for k, x in v.items()) + " }"
    if isinstance(v, float) and not np.isfinite(v):
        return "nan" if np.isnan(v) else ("inf" if v > 0 else "-inf")
    return repr(v)


@pytest.fixture(scope="module")
def good(tmp_path_factory):
    """A clean pass directory (the paper's scenario, H-H(5)) and its layout.csv, for the tests
    that break one thing in a copy of it."""
    from arraycal.io.passdir import write_layout, write_pass
    from arraycal.simulate import simulate

    root = tmp_path_factory.mktemp("good")
    passes, _, layout = simulate(scenario(), "H-H(5)", seed=0)
    write_pass(passes[0], root / "pass1")
    write_layout(layout, root / "layout.csv")
    return root
