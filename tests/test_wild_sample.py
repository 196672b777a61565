"""One wild value among good ones (issue 15): a coil-on sample with a lost digit must not move the
estimate or inflate its sigma (twin experiments against the clean solve), and the screens that
find such samples (estimator, start search, monitor) leave a run of bad samples, and clean data,
alone."""

import dataclasses

import numpy as np
import pytest

from arraycal import weighting
from arraycal.api import solve_passes
from arraycal.data import Series
from arraycal.io.streams import spikes
from arraycal.search import _spikes
from arraycal.settings import SolveSettings
from arraycal.simulate import simulate

from .conftest import scenario


def lose_a_digit(value):
    """``value`` with the first digit of its integer part dropped (-43358.8 -> -3358.8)."""
    text = repr(float(value))
    k = 1 if text.startswith("-") else 0
    return float(text[:k] + text[k + 1 :])


def strongest_coil_on_sample(p, sid):
    s = p.sensors[sid]
    on = np.interp(s.time_s, p.nav.time_s, p.nav.current_A) != 0
    dev = np.linalg.norm(s.b_nT - np.median(s.b_nT, axis=0), axis=1)
    return int(np.argmax(np.where(on, dev, -1.0)))


def solve_one(passes, layout):
    return solve_passes(passes, SolveSettings(), layout).sensors[0]


@pytest.fixture(scope="module", params=["H-H(5)", "L-L(5)"])
def twin(request):
    passes, truth, layout = simulate(scenario(), request.param, seed=0)
    p = passes[0]
    sid = next(iter(p.sensors))
    k = strongest_coil_on_sample(p, sid)
    b = p.sensors[sid].b_nT.copy()
    b[k, 2] = lose_a_digit(b[k, 2])
    assert abs(b[k, 2] - p.sensors[sid].b_nT[k, 2]) > 1e4  # tens of thousands of nT off
    wild = dataclasses.replace(p, sensors={sid: Series(p.sensors[sid].time_s, b)})
    return passes, [wild], truth, layout


def test_one_wild_sample_neither_moves_the_estimate_nor_inflates_its_sigma(twin):
    clean_passes, wild_passes, truth, layout = twin
    clean, wild = solve_one(clean_passes, layout), solve_one(wild_passes, layout)
    assert clean.status == "ok" and wild.status == "ok", (clean.note, wild.note)
    sigma = np.linalg.norm(clean.sigma[:3])
    assert np.linalg.norm(wild.sigma[:3]) < 1.05 * sigma
    assert np.linalg.norm(wild.pose[:3] - clean.pose[:3]) < 0.25 * sigma
    assert wild.downweighted >= clean.downweighted + 1
    # both within 3 sigma of the truth
    for r in (clean, wild):
        assert np.linalg.norm(r.pose[:3] - truth.pose[0, :3]) < 3 * sigma


def test_without_the_rejection_the_wild_sample_spoils_the_solve(twin, monkeypatch):
    # the mechanism the test above relies on: at full weight in the first solve the sample
    # stops IPOPT; with Huber's weight alone it leaves huber_threshold * e in the chi-square
    # (every sigma grows by its square root) and fails the goodness of fit
    _, wild_passes, _, layout = twin
    monkeypatch.setattr(weighting, "WILD", np.inf)
    wild = solve_one(wild_passes, layout)
    assert wild.status != "ok"


def test_isolated_wild_takes_single_samples_only():
    rng = np.random.default_rng(1)
    e = np.sqrt(rng.chisquare(3, 1000))
    sensor = np.repeat([0, 1], 500)
    block = np.repeat([0, 1, 2, 3], 250)
    assert not weighting.isolated_wild(e, sensor, block, 2).any()  # clean: nothing
    e1 = e.copy()
    e1[[100, 700]] = 1e4  # one in each sensor
    assert np.flatnonzero(weighting.isolated_wild(e1, sensor, block, 2)).tolist() == [100, 700]
    e2 = e.copy()
    e2[[100, 101]] = 1e4  # two in a row: a stretch that misfits, left to the gates
    assert not weighting.isolated_wild(e2, sensor, block, 2).any()
    e3 = e.copy()
    e3[[249, 250]] = 1e4  # neighbours in the array, but the ends of two blocks
    assert weighting.isolated_wild(e3, sensor, block, 2).sum() == 2
    e4 = e.copy()
    e4[10:400:20] = 1e4  # 20 of a sensor's 500 (4 %): a misfit, not wild samples
    assert not weighting.isolated_wild(e4, sensor, block, 2).any()
    e5 = e * 30  # everything far off (a start far from the answer): only what stands out
    e5[100] = 300.0  # above WILD but within 10 medians
    assert not weighting.isolated_wild(e5, sensor, block, 2).any()


def dipole_pass(depth_m, n=200, step_m=0.4):
    """Field magnitudes (nT) of a coil passing over a sensor ``depth_m`` below, in time order."""
    x = (np.arange(n) - n / 2) * step_m
    return 1.6e7 / (x**2 + depth_m**2) ** 1.5


def test_search_skips_a_wild_reading_but_no_steep_peak():
    for depth in (3.0, 10.0, 30.0):
        mag = dipole_pass(depth)
        assert not _spikes(mag).any(), depth
        wild = mag.copy()
        wild[37] = 4e4
        assert np.flatnonzero(_spikes(wild)).tolist() == [37]


def test_monitor_spikes_are_single_jumps_not_the_field_changing():
    rng = np.random.default_rng(2)
    t = np.arange(3000) * 0.2
    base = np.array([-3000.0, 33800.0, -36800.0])
    b = base + np.cumsum(rng.normal(0, 0.3, (t.size, 3)), axis=0)  # a wandering field
    b[1500:] += [0.0, 60.0, -40.0]  # a sudden commencement: a step, kept
    b += 5 * np.sin(2 * np.pi * t / 30)[:, None]  # pulsations, kept
    bad, _ = spikes(b)
    assert not bad.any()
    b[[400, 2200], 1] /= 10  # two lost digits
    bad, dev = spikes(b)
    assert np.flatnonzero(bad).tolist() == [400, 2200]
    assert dev[400] > 1e4
