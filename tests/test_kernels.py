"""The compiled kernels and the joint NLP's derivatives: conventions and numbers pinned against
casadi's virtual machine, finite differences and a dense assembly."""

from dataclasses import replace

import casadi as ca
import numpy as np
import pytest

from arraycal.estimate import solve
from arraycal.joint import JointNLP
from arraycal.kernels import Kernels
from arraycal.model import CoilGeometry
from arraycal.nlp import (
    DATA_FIELDS,
    N_BLOCK,
    Samples,
    kernels,
    navigation_covariance,
    whitening,
)
from arraycal.prepare import prepare
from arraycal.problem import Problem
from arraycal.settings import SolveSettings
from arraycal.simulate import simulate
from arraycal.starts import window

from .conftest import noise_only, scenario

COIL = CoilGeometry()


def random_inputs(rng, n=500, blocks=7):
    z = rng.normal(size=(blocks, N_BLOCK)) * 0.01
    z[:, :2] = rng.normal(size=(blocks, 2)) * 5
    z[:, 2] = -30 + rng.normal(size=blocks)
    z[:, 3:6] = rng.uniform(-np.pi, np.pi, size=(blocks, 3)) * [1, 0.2, 0.2]
    cp = rng.normal(size=(n, 6)) * [20, 20, 0.1, 1, 0.05, 0.05]
    cpr = rng.normal(size=(n, 6)) * 0.1
    at = rng.uniform(4000, 6000, size=(n, 1))
    dm, b = rng.normal(size=(n, 3)), rng.normal(size=(n, 3)) * 100
    w = (np.eye(3) + 0.1 * rng.normal(size=(n, 3, 3))).reshape(n, 9)
    block = rng.integers(0, blocks, n)
    return z, block, [cp, cpr, at, dm, b], w


@pytest.fixture
def vm(monkeypatch):
    """The same kernels on casadi's virtual machine."""
    functions = list(kernels(COIL).functions.values())
    monkeypatch.setenv("ARRAYCAL_COMPILE", "0")
    return Kernels(functions)


def test_compiled_kernels_equal_casadis_virtual_machine(vm):
    k = kernels(COIL)
    if not k.compiled:
        pytest.skip("no C compiler: the virtual machine is all there is")
    rng = np.random.default_rng(0)
    z, block, data, w = random_inputs(rng)
    cases = {
        "residual": (z, block, *data, w),
        "linearised": (z, block, *data, w),
        "navigation": (z, block, *data),
        "noise": (z, block, *data, rng.uniform(0.01, 1.0, size=(len(block), 7))),
        "field": (z[:, :3], block, data[0][:, :3], rng.normal(size=(len(block), 9)), *data[2:4]),
    }
    for name, args in cases.items():
        for a, b in zip(k.run(name, *args), vm.run(name, *args)):
            np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-9 * np.abs(b).max())


def test_jacobians_are_row_by_row_and_match_finite_differences():
    rng = np.random.default_rng(1)
    z, block, data, w = random_inputs(rng, n=40, blocks=1)
    k = kernels(COIL)
    r, j = k.run("linearised", z, block, *data, w)
    j = j.reshape(-1, 3, N_BLOCK)
    np.testing.assert_array_equal(r, k.run("residual", z, block, *data, w)[0])
    for a in range(N_BLOCK):
        h = 1e-6 * max(1.0, abs(z[0, a]))
        zp, zm = z.copy(), z.copy()
        zp[0, a] += h
        zm[0, a] -= h
        fd = k.run("residual", zp, block, *data, w)[0] - k.run("residual", zm, block, *data, w)[0]
        scale = max(1.0, np.abs(j[:, :, a]).max())
        np.testing.assert_allclose(j[:, :, a], fd / (2 * h), rtol=1e-5, atol=1e-5 * scale)
    raw, jn = k.run("navigation", z, block, *data)
    eye = np.tile(np.eye(3).ravel(), (len(block), 1))
    np.testing.assert_allclose(raw, k.run("residual", z, block, *data, eye)[0], rtol=1e-13)
    jn = jn.reshape(-1, 3, 6)
    for a in range(6):
        cp_p, cp_m = data[0].copy(), data[0].copy()
        cp_p[:, a] += 1e-6
        cp_m[:, a] -= 1e-6
        fd = k.run("navigation", z, block, cp_p, *data[1:])[0]
        fd = (fd - k.run("navigation", z, block, cp_m, *data[1:])[0]) / 2e-6
        np.testing.assert_allclose(jn[:, :, a], fd, rtol=1e-5, atol=1e-5)


def small_problem():
    """Two passes of the paper's scenario with its noise: one sensor, two blocks."""
    passes, _, layout = simulate(scenario(noise_only), "L-L(5)", seed=4)
    obs = prepare(passes)
    opt = SolveSettings()
    p = Problem.build(obs, opt, layout=layout)
    return p.unknowns, p.blocks, p.mean, p.sigma, opt, layout


def test_joint_nlp_gradient_and_hessian_match_a_dense_assembly():
    unk, blocks, mu, sig, opt, layout = small_problem()
    samples = Samples(blocks)
    problem = JointNLP(samples, unk, mu, sig, opt=opt)
    rng = np.random.default_rng(3)
    problem.weights = np.tile(np.eye(3).ravel() / 0.5, (samples.n, 1))
    x = np.zeros(unk.n)
    x[unk.sensor(0)[:6]] = [*layout.pose[0, :3], 0.1, 0.02, -0.03]
    x += rng.normal(size=unk.n) * unk.scale * 1e-3
    xs = x / unk.scale
    f, grad, vals = problem.linearisation(xs)
    # dense: J (3N x n) of the whitened residuals in the NLP's variable, plus the priors
    r, j = samples.linearised(x, problem.weights)
    dense = np.zeros((r.size, unk.n))
    for i, b in enumerate(blocks):
        rows = samples.rows(i)
        dense[3 * rows.start : 3 * rows.stop][:, b.z_index] = j[rows].reshape(-1, N_BLOCK)
    dense *= unk.scale
    prior = np.isfinite(sig) & (sig > 0)
    e = (x - mu)[prior] / sig[prior]
    assert f == pytest.approx(0.5 * (r.ravel() @ r.ravel() + e @ e), rel=1e-12)
    expect_grad = dense.T @ r.ravel()
    expect_grad[prior] += e / sig[prior] * unk.scale[prior]
    np.testing.assert_allclose(grad, expect_grad, rtol=1e-9, atol=1e-9 * np.abs(grad).max())
    expect_h = dense.T @ dense + np.diag(
        np.where(prior, unk.scale / np.where(prior, sig, 1), 0) ** 2
    )
    h = np.array(ca.DM(problem.sparsity, vals))
    np.testing.assert_allclose(np.triu(expect_h), h, rtol=1e-9, atol=1e-9 * np.abs(h).max())
    # and the gradient is the objective's: central differences of value()
    for a in (0, 3, 6, unk.moment, unk.offsets):
        d = np.zeros(unk.n)
        d[a] = 1e-6
        fd = (problem.value(xs + d) - problem.value(xs - d)) / 2e-6
        assert fd == pytest.approx(grad[a], rel=1e-5, abs=1e-6 * np.abs(grad).max())


def test_without_a_compiler_the_solve_gives_the_same_answer(monkeypatch):
    passes, _, layout = simulate(scenario(noise_only), "L-L(5)", seed=5)
    obs = prepare(passes)
    compiled = solve(obs, SolveSettings(), layout).sensors[0]
    monkeypatch.setenv("ARRAYCAL_COMPILE", "0")
    kernels.cache_clear()
    try:
        assert not kernels(COIL).compiled
        vm = solve(obs, SolveSettings(), layout).sensors[0]
    finally:
        monkeypatch.delenv("ARRAYCAL_COMPILE")
        kernels.cache_clear()
    np.testing.assert_allclose(vm.pose, compiled.pose, rtol=0, atol=1e-8)
    np.testing.assert_allclose(vm.sigma, compiled.sigma, rtol=1e-6)


def test_blocks_of_two_coils_are_evaluated_each_with_its_own_kernels():
    unk, blocks, *_ = small_problem()
    other = replace(blocks[0], obs=replace(blocks[0].obs, coil=CoilGeometry(2.5, 2.0, 150)))
    mixed = [blocks[0], other, blocks[0]]  # rows are grouped by coil: the third before the second
    x = np.zeros(unk.n)
    x[unk.sensor(0)[:3]] = [-5.0, -5.0, -30.0]
    samples = Samples(mixed)
    assert samples.start[2] < samples.start[1]
    joint = samples.split(samples.raw_residual(x))
    for b, r in zip(mixed, joint):
        np.testing.assert_array_equal(r, Samples([b]).raw_residual(x))
    assert np.abs(joint[1] - joint[0]).max() > 1.0


def test_windowed_samples_are_the_kernels_inputs_without_a_copy():
    # ``starts.window`` packs the samples it keeps into one array per field: ``Samples`` takes
    # those arrays as they are, with the values a concatenation of the blocks' gives
    passes, _, layout = simulate(scenario(noise_only), "L-L(5)", seed=4)
    obs = prepare(passes)
    opt = SolveSettings().effective()
    start = {o.sensor_id: layout.pose[0] for o in obs}
    kept = window(obs, start, opt)
    assert 10 < sum(map(len, kept)) < sum(map(len, obs))
    samples = Samples(Problem.build(kept, opt, layout=layout).blocks)
    for k, d in zip(DATA_FIELDS, samples.data):
        assert all(np.shares_memory(d, getattr(o, k)) for o in kept)
        whole = np.concatenate([np.reshape(getattr(o, k), (len(o), -1)) for o in kept])
        np.testing.assert_array_equal(d, whole)
    # blocks that are not one array's rows in order (here one block's three times) are copied
    blocks = samples.blocks[:1] * 3
    assert not np.shares_memory(Samples(blocks).data[0], blocks[0].obs.coil_pose)


def test_kernels_a_chunk_at_a_time_give_what_the_whole_gives(monkeypatch):
    # the residual (its whitening scaled per sample) and the noise kernel (variances per
    # block) over chunks of blocks: the numbers of one run over every sample, to the bit
    import arraycal.nlp as nlp

    unk, blocks, *_ = small_problem()
    monkeypatch.setattr(nlp, "CHUNK_ROWS", 600)
    samples = Samples(blocks[:1] * 3)
    assert len(samples.chunks) == 2
    rng = np.random.default_rng(6)
    x = np.zeros(unk.n)
    x[unk.sensor(0)[:3]] = [-5.0, -5.0, -30.0]
    w = (np.eye(3) + 0.1 * rng.normal(size=(samples.n, 3, 3))).reshape(-1, 9)
    scale = rng.uniform(0, 2, samples.n)
    np.testing.assert_array_equal(
        samples.residual(x, w, scale), samples._run("residual", x, w * scale[:, None])[0]
    )
    v = rng.uniform(0.01, 1.0, size=(3, 7))
    got = samples.noise(x, v)
    whole = samples._run("noise", x, v[samples.block])
    for a, b in zip(got, whole):
        np.testing.assert_array_equal(a, b.reshape(a.shape))


def test_whitening_is_the_inverse_cholesky_factor():
    rng = np.random.default_rng(4)
    a = rng.normal(size=(500, 3, 3))
    cov = a @ a.transpose(0, 2, 1) + np.diag([1e-4, 1e2, 1.0])  # badly scaled, still definite
    w = whitening(cov)
    ref = np.linalg.inv(np.linalg.cholesky(cov)).reshape(-1, 9)
    np.testing.assert_allclose(w, ref, rtol=1e-9, atol=1e-12 * np.abs(ref).max())
    m = w.reshape(-1, 3, 3)
    np.testing.assert_allclose(
        m @ cov @ m.transpose(0, 2, 1), np.broadcast_to(np.eye(3), cov.shape), atol=1e-8
    )
    assert np.all(np.triu(m, 1) == 0)
    with pytest.raises(np.linalg.LinAlgError):
        whitening(np.array([np.diag([1.0, -1.0, 1.0])]))


def test_normals_a_chunk_at_a_time_are_those_of_the_whole_jacobian(monkeypatch):
    import arraycal.nlp as nlp

    unk, blocks, mu, sig, opt, layout = small_problem()
    monkeypatch.setattr(nlp, "CHUNK_ROWS", 600)  # blocks never split: two chunks of three
    blocks = blocks[:1] * 3
    samples = Samples(blocks)
    assert [len(part) for _, _, part in samples.chunks] == [2, 1]
    w = np.tile(np.eye(3).ravel() / 0.5, (samples.n, 1))
    x = np.zeros(unk.n)
    x[unk.sensor(0)[:6]] = [*layout.pose[0, :3], 0.1, 0.02, -0.03]
    r, j = samples.linearised(x, w)
    seen = []
    h, g, sq = samples.linearised_normals(x, w, each=lambda i, rb, jb: seen.append(i))
    assert sorted(seen) == list(range(len(blocks)))
    for i in range(len(blocks)):
        jb, rb = j[samples.rows(i)].reshape(-1, samples.width), r[samples.rows(i)].ravel()
        np.testing.assert_allclose(h[i], jb.T @ jb, rtol=1e-13, atol=1e-300)
        np.testing.assert_allclose(g[i], jb.T @ rb, rtol=1e-13, atol=1e-300)
        assert sq[i] == pytest.approx(rb @ rb, rel=1e-13)


def test_the_noise_kernel_is_the_navigation_covariance_through_the_model_whitened():
    # the reweighting's kernel against numpy: the navigation Jacobian's covariance (position
    # and attitude parts) plus the sensor's, whitened by the inverse Cholesky factor
    rng = np.random.default_rng(5)
    z, block, data, _ = random_inputs(rng, n=300)
    v = rng.uniform(0.01, 1.0, size=(len(block), 7)) * [1e-4, 1e-4, 1e-4, 1e-6, 1e-6, 1e-6, 1]
    k = kernels(COIL)
    raw, traces, w, e = k.run("noise", z, block, *data, v)
    raw_n, jn = k.run("navigation", z, block, *data)
    jn = jn.reshape(-1, 3, 6)
    parts = [navigation_covariance(jn[:, :, c], v[:, c]) for c in (slice(0, 3), slice(3, 6))]
    cov = parts[0] + parts[1] + v[:, 6, None, None] * np.eye(3)
    np.testing.assert_allclose(raw, raw_n, rtol=1e-12)
    np.testing.assert_allclose(traces, np.trace(parts, axis1=2, axis2=3).T, rtol=1e-10)
    np.testing.assert_allclose(w, whitening(cov), rtol=1e-9, atol=1e-12)
    wm = w.reshape(-1, 3, 3)
    np.testing.assert_allclose(
        wm @ cov @ wm.transpose(0, 2, 1), np.tile(np.eye(3), (300, 1, 1)), atol=1e-9
    )
    np.testing.assert_allclose(
        e[:, 0], np.linalg.norm(np.einsum("nij,nj->ni", wm, raw), axis=1), rtol=1e-10
    )
