"""The closed loop on scenarios/array24.toml in its harbour (scenarios/array24-site.toml): the
issue's numbers, asserted on the demo's seed."""

import json

import pytest

from arraycal.loop import closed_loop

from .conftest import ROOT

pytestmark = pytest.mark.filterwarnings("ignore:not determined by the data")


@pytest.fixture(scope="module")
def loop(tmp_path_factory):
    out = tmp_path_factory.mktemp("loop")
    result = closed_loop(
        ROOT / "scenarios" / "array24.toml", ROOT / "scenarios" / "array24-site.toml", out, seed=3
    )
    return result, out


def test_first_pass_leaves_sensors_the_follow_up_brings_to_the_target(loop):
    result, _ = loop
    short = result.first_short
    assert short, "the weather window leaves the first pass short somewhere"
    served = {sid for line in _plan_rows(loop[1] / "plan2" / "plan.csv") for sid in line}
    assert set(short) <= served, "every sensor short after the first pass gets a line"
    assert result.coil_on_ratio <= 0.40
    assert result.meet_target == len(result.final) == 24


def test_every_true_error_within_three_reported_sigma(loop):
    result, out = loop
    assert all(r.within_3_sigma for r in result.final)
    assert all(r.status == "ok" for r in result.final)
    doc = json.loads((out / "loop.json").read_text())
    assert 3.0 < doc["final"]["mean_nees"] < 9.0  # chi-square(6) mean over 24 sensors


def _plan_rows(path):
    rows = [r for r in path.read_text().splitlines() if r and not r.startswith("#")]
    head = rows[0].split(",")
    return [r.split(",")[head.index("purpose")].split() for r in rows[1:]]
