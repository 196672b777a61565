"""The navigation noise shared by the sensors at one epoch (``arraycal.navcorr``): its share of
the covariance against a brute-force sandwich over the full unknown vector."""

import numpy as np
import pytest

from arraycal.covariance import posterior
from arraycal.navcorr import epoch_covariance
from arraycal.nlp import Samples
from arraycal.prepare import prepare
from arraycal.problem import Problem
from arraycal.settings import SolveSettings
from arraycal.simulate import simulate
from arraycal.weighting import initial_noise, reweight

from .conftest import scenario
from .test_estimate import many_sensor_scenario


def brute_force(problem, samples, x, weights, factor):
    """The covariance of the estimate's reduced unknowns (sensors' 12 each, then the shared)
    without and with the correlation, from dense matrices over every unknown (the background
    errors too): H^-1 and H^-1 (J^T S J / f + P) H^-1, with J the whitened Jacobian, S the
    whitened readings' covariance (identity plus, between two readings at one epoch, W_i N_i V
    N_j^T W_j^T, N the model's sensitivity to the navigation pose from its own kernel), P the
    priors' information and f a variance factor on every reading (and on the background errors'
    priors, as ``arraycal.covariance.posterior`` applies it)."""
    unk = problem.unknowns
    _, jac = samples.linearised(x, weights)
    _, jn = samples.navigation(x)
    w = weights.reshape(-1, 3, 3)
    wn = np.einsum("nij,njk->nik", w, jn)  # whitened sensitivity to the navigation (N, 3, 6)
    full = np.zeros((samples.n, 3, unk.n))
    epoch, var = [], np.zeros((samples.n, 6))
    for i, b in enumerate(samples.blocks):
        rows = samples.rows(i)
        full[rows.start : rows.stop, :, b.z_index] = jac[rows]
        epoch += [(b.pass_index, t) for t in b.obs.time_s]
        var[rows] = problem.pass_noise[b.pass_index].nav_variance()
    free = problem.free
    prior = np.where(np.isfinite(problem.sigma), 1 / np.square(problem.sigma), 0.0)
    # the posterior's convention: the variance factor scales a block's data with its background
    # error's prior (marginalised first, then scaled)
    prior[unk.offsets :] /= factor
    jf = full.reshape(-1, unk.n)[:, free]
    h = jf.T @ jf / factor + np.diag(prior[free])
    cross = np.zeros((free.sum(), free.sum()))
    by_epoch = {}
    for i, key in enumerate(epoch):
        by_epoch.setdefault(key, []).append(i)
    for rows in by_epoch.values():
        for i in rows:
            for j in rows:
                if i != j:
                    s = wn[i] @ np.diag(var[i]) @ wn[j].T  # (3, 3)
                    cross += full[i][:, free].T @ s @ full[j][:, free]
    h_inv = np.linalg.inv(h)
    extra = h_inv @ (cross / factor) @ h_inv
    # back to the reduced unknowns: the sensors' 12 and the shared, free or not
    keep = np.arange(unk.offsets)
    out = []
    for m in (h_inv, extra):
        big = np.full((unk.n, unk.n), np.nan)
        big[np.ix_(free, free)] = m
        out.append(big[np.ix_(keep, keep)])
    return out


@pytest.mark.parametrize(
    "factor, own, chunk", [(1.0, False, None), (2.5, False, 1), (1.0, True, None)]
)
def test_the_epochs_shared_navigation_noise_matches_a_brute_force_sandwich(
    factor, own, chunk, monkeypatch
):
    """``own``: the layout puts one sensor on a clock of its own (blocks of 21 unknowns, more
    shared ones); its samples keep the navigation's stamps here, so they still pair.
    ``chunk``: the Jacobians linearised a block at a time."""
    if chunk:
        monkeypatch.setattr("arraycal.nlp.CHUNK_ROWS", chunk)
    sc = scenario(lambda d: many_sensor_scenario(d, n=4, seed=3))
    passes, truth, layout = simulate(sc, "L-L(5)", seed=2)
    opt = SolveSettings().effective()
    if own:
        layout.clock = [sid if k == 1 else None for k, sid in enumerate(layout.ids)]
    problem = Problem.build(prepare(passes), opt, layout=layout if own else None)
    assert problem.unknowns.width == (21 if own else 20)
    samples = Samples(problem.blocks)
    x = np.zeros(problem.unknowns.n)
    for k in range(len(truth.ids)):
        x[problem.unknowns.sensor(k)[:6]] = truth.pose[k]
    sigma = [initial_noise(problem, k, opt) for k in range(len(truth.ids))]
    weights, _, _, nav_factor, _ = reweight(problem, samples, x, sigma, opt=opt, robust=False)
    assert np.all(nav_factor == 1)  # the simulator's pass.toml gives the navigation noise
    h, _, sq = samples.linearised_normals(x, weights)
    post = posterior(
        problem, list(zip(h, sq)), lambda chi2, dof: factor, min_information=opt.min_information
    )
    sensors, shared = epoch_covariance(
        problem,
        samples,
        x=x,
        weights=weights,
        nav_factor=nav_factor,
        normals=h,
        post=post,
        min_information=opt.min_information,
    )
    cov, extra = brute_force(problem, samples, x, weights, factor)
    k_n, n = len(truth.ids), 12
    s = slice(n * k_n, None)
    # the posterior itself is the brute force's H^-1 (the check of the check)
    np.testing.assert_allclose(post.shared_cov, cov[s, s], rtol=1e-6, atol=1e-14)
    fs = np.isfinite(np.diag(post.shared_cov))
    np.testing.assert_allclose(shared[np.ix_(fs, fs)], extra[s, s][np.ix_(fs, fs)], rtol=1e-6)
    for k in range(k_n):
        b = slice(n * k, n * (k + 1))
        np.testing.assert_allclose(post.sensor_cov[k], cov[b, b], rtol=1e-6, atol=1e-16)
        f = np.isfinite(np.diag(post.sensor_cov[k]))
        scale = np.sqrt(np.outer(np.diag(cov[b, b])[f], np.diag(cov[b, b])[f]))
        np.testing.assert_allclose(
            sensors[k][np.ix_(f, f)] / scale, extra[b, b][np.ix_(f, f)] / scale, atol=1e-8
        )
    # and it matters: the attitude biases' variance grows by a good part
    heading = problem.unknowns.passes(0)[0] - problem.unknowns.moment
    assert shared[heading, heading] > 0.3 * post.shared_cov[heading, heading]
