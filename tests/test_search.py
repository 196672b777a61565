"""The search for starting poses: its field against the numpy forward model, and Wahba's
closed-form attitude against direct evaluation and other rotations."""

import numpy as np
import pytest

from arraycal.frames import world2body_matrix
from arraycal.model import CoilGeometry, coil_field_world
from arraycal.search import model_vectors, wahba

COIL = CoilGeometry()


def test_search_field_equals_the_numpy_forward_model():
    rng = np.random.default_rng(2)
    cand = rng.normal(size=(30, 3)) * [20, 20, 5] - [0, 0, 30]
    cp = rng.normal(size=(25, 6)) * [20, 20, 0.1, 2, 0.05, 0.05]
    at, dm = np.full(25, 5000.0), rng.normal(size=(25, 3))
    v = model_vectors(cand, cp, at, dm, coil=COIL)
    for m in (0, 17):
        ref = np.array(coil_field_world(cand[m], cp.T, COIL, at)).T + dm
        np.testing.assert_allclose(v[:, m], ref, rtol=1e-11, atol=1e-9)


def test_wahba_gives_the_best_proper_rotation_and_its_cost():
    rng = np.random.default_rng(6)
    n = 60
    truth = world2body_matrix(1.1, 0.3, -0.4)
    v = rng.normal(size=(3, n, 3)) * 100
    w = v[0] @ truth.T + rng.normal(size=(n, 3))  # candidate 0 is right, the others noise
    w_mirror = v[1] * [1, 1, -1]  # a reflection: no proper rotation fits it exactly
    for data in (w, w_mirror):
        b = np.einsum("ni,mnj->mij", data, v)
        r, cost = wahba(b, (data * data).sum(), (v * v).sum(axis=(1, 2)))
        _, cost_only = wahba(b, (data * data).sum(), (v * v).sum(axis=(1, 2)), rotations=False)
        np.testing.assert_allclose(cost_only, cost, rtol=1e-10)
        for m in range(3):
            assert np.linalg.det(r[m]) == pytest.approx(1.0)
            np.testing.assert_allclose(r[m] @ r[m].T, np.eye(3), atol=1e-12)
            direct = np.sum((data - v[m] @ r[m].T) ** 2)
            assert cost[m] == pytest.approx(direct, rel=1e-9)
            # no other rotation fits better: random ones and small turns of the solution
            for k in range(200):
                a = rng.uniform(-np.pi, np.pi, 3) * (1.0 if k < 100 else 1e-3)
                other = world2body_matrix(*a) @ r[m] if k >= 100 else world2body_matrix(*a)
                assert np.sum((data - v[m] @ other.T) ** 2) >= direct * (1 - 1e-12)
    np.testing.assert_allclose(wahba(np.einsum("ni,mnj->mij", w, v), 0, 0)[0][0], truth, atol=1e-2)


@pytest.mark.parametrize("radius", [1.5, 30.0])
def test_a_search_in_the_layout_s_box_finds_the_sensor(radius):
    # the grid's step grows with depth but keeps three steps across a tight box
    from arraycal.prepare import prepare
    from arraycal.search import search_minima
    from arraycal.simulate import simulate

    from .conftest import noise_only, scenario

    passes, truth, _ = simulate(scenario(noise_only), "L-L(5)", seed=4)
    obs = prepare(passes)
    x, y, z = truth.pose[0, :3] + [0.4, -0.3, 0.2]  # the layout a little off
    found = search_minima(obs, near=(x, y, z, radius, radius / 2))
    assert np.linalg.norm(found[0][0][:3] - truth.pose[0, :3]) < 1.5  # its basin: the NLP ends it


@pytest.mark.parametrize("near", [None, (5.0, -3.0, -30.0, 30.0, 15.0)])
def test_the_grid_on_a_few_samples_first_finds_the_minima_of_the_grid_on_all(near, monkeypatch):
    # the grid costed on GRID_SAMPLES first, its best share again on every sample: the same
    # minima, to the last digit, as costing the whole grid on every sample
    from arraycal import search
    from arraycal.prepare import prepare
    from arraycal.simulate import simulate

    from .conftest import noise_only, scenario

    passes, truth, _ = simulate(scenario(noise_only), "H-L(5)", seed=2)
    obs = prepare(passes)
    if near is not None:
        near = (*(truth.pose[0, :3] + [3.0, -2.0, 1.0]), *near[3:])
    calls = []
    costs = search._costs
    monkeypatch.setattr(
        search, "_costs", lambda c, *a, **k: calls.append(len(c)) or costs(c, *a, **k)
    )
    two_stage = search.search_minima(obs, near=near)
    assert calls[1] < calls[0] / 10  # the second stage costs a small share of the grid again
    monkeypatch.setattr(search, "GRID_SAMPLES", 10_000)
    whole = search.search_minima(obs, near=near)
    assert len(two_stage) == len(whole)
    for (p, d), (q, e) in zip(two_stage, whole):
        np.testing.assert_array_equal(p, q)
        assert d == e
