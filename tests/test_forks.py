"""arraycal.forks: a map shared among forked children, and the sensors' searches run on it."""

import os
import signal
import warnings

import numpy as np
import pytest

from arraycal.forks import forked_map
from arraycal.kernels import cores_to_use


@pytest.fixture
def deadline():
    """A child that never ends (an OpenMP region waiting for threads it does not have) fails
    the test instead of hanging it."""

    def expired(*_):
        raise TimeoutError("a forked map did not finish in 120 s")

    before = signal.signal(signal.SIGALRM, expired)
    signal.alarm(120)
    yield
    signal.alarm(0)
    signal.signal(signal.SIGALRM, before)


@pytest.mark.parametrize("workers, n", [(2, 7), (3, 10), (4, 2), (2, 1), (2, 0)])
def test_the_map_in_order_in_other_processes(workers, n, deadline):
    out = forked_map(lambda x: (x * x, os.getpid()), range(n), workers)
    assert [v for v, _ in out] == [x * x for x in range(n)]
    pids = {p for _, p in out}
    if min(workers, n) > 1:
        assert os.getpid() not in pids and len(pids) == min(workers, n)


def test_in_place_with_one_worker_or_without_fork(monkeypatch):
    assert {p for p in forked_map(lambda _: os.getpid(), range(4), 1)} == {os.getpid()}
    monkeypatch.setenv("ARRAYCAL_FORK", "0")
    assert {p for p in forked_map(lambda _: os.getpid(), range(4), 2)} == {os.getpid()}


def test_a_childs_error_is_raised_in_the_parent(deadline):
    def f(x):
        if x == 3:
            raise KeyError(f"item {x}")
        return x

    with pytest.raises(KeyError, match="item 3"):
        forked_map(f, range(6), 2)
    with pytest.raises(RuntimeError, match="Unpicklable: a lock"):
        forked_map(lambda x: _raise_unpicklable() if x else x, range(2), 2)
    with pytest.raises(RuntimeError, match="without its results"):
        forked_map(lambda x: os._exit(3) if x else x, range(2), 2)


class Unpicklable(Exception):
    def __init__(self):
        super().__init__("a lock")
        self.lock = __import__("threading").Lock()


def _raise_unpicklable():
    raise Unpicklable()


def test_in_child_runs_first_in_each_child(deadline):
    seen = []
    out = forked_map(lambda _: list(seen), range(4), 2, in_child=lambda: seen.append(os.getpid()))
    assert all(len(s) == 1 and s[0] != os.getpid() for s in out) and seen == []


def test_compiled_kernels_in_children_after_the_parent_ran_them(deadline):
    """GNU OpenMP has no fork handler: a child's parallel region would wait for the parent's
    threads for ever; ``kernels.one_thread`` keeps the children's loop to their own thread,
    and the numbers are the same."""
    import casadi as ca

    from arraycal.kernels import Kernels, one_thread

    z, d = ca.SX.sym("z", 3), ca.SX.sym("d", 2)
    kern = Kernels([ca.Function("forks_test", [z, d], [ca.sumsqr(z) * d[0] + d[1]])])
    if not kern.compiled:
        pytest.skip("no C compiler: the kernels run in casadi's virtual machine")
    rng = np.random.default_rng(0)
    zs, block, data = rng.random((4, 3)), rng.integers(0, 4, 50_000), rng.random((50_000, 2))
    here = kern.run("forks_test", zs, block, data)[0]  # the parent's OpenMP threads started
    there = forked_map(
        lambda k: kern.run("forks_test", zs, block[k::2], data[k::2])[0],
        range(2),
        2,
        in_child=one_thread,
    )
    np.testing.assert_array_equal(np.concatenate(there), np.concatenate([here[0::2], here[1::2]]))


def test_the_searches_forked_are_those_in_place(monkeypatch, deadline):
    from arraycal.prepare import prepare
    from arraycal.scenario import load_scenario
    from arraycal.settings import SolveSettings
    from arraycal.simulate import simulate
    from arraycal.starts import searched_starts

    from .conftest import ROOT

    passes, _, layout = simulate(load_scenario(ROOT / "scenarios" / "array24.toml"), None, seed=1)
    obs = prepare(passes)
    ids = list(dict.fromkeys(o.sensor_id for o in obs))
    opt = SolveSettings(start="layout").effective()
    monkeypatch.setattr("arraycal.starts.cores_to_use", lambda: 2)
    forked = searched_starts(obs, ids, opt, layout, given={ids[0]: "given"})
    monkeypatch.setenv("ARRAYCAL_FORK", "0")
    in_place = searched_starts(obs, ids, opt, layout)
    assert forked[ids[0]] == "given" and len(ids) == 24
    for sid in ids[1:]:
        assert len(forked[sid]) == len(in_place[sid])
        for (p, c), (q, d) in zip(forked[sid], in_place[sid]):
            np.testing.assert_array_equal(p, q)
            assert c == d


def test_a_studys_worker_keeps_to_its_share(monkeypatch):
    from arraycal.kernels import available_cores

    monkeypatch.setenv("OMP_NUM_THREADS", "1")
    assert cores_to_use() == 1
    for unset in ("", "many", "0"):
        monkeypatch.setenv("OMP_NUM_THREADS", unset)
        assert cores_to_use() == available_cores()
    monkeypatch.delenv("OMP_NUM_THREADS")
    assert cores_to_use() == available_cores()


def test_the_heap_is_given_back_every_so_many_bytes_freed(monkeypatch):
    from arraycal import heap

    calls = []
    monkeypatch.setattr(heap, "give_back", lambda: calls.append(1))
    giver = heap.Giver()
    for _ in range(10):
        giver.freed(heap.TRIM_EVERY_BYTES // 4)
    assert len(calls) == 2 and giver.pending == 2 * heap.TRIM_EVERY_BYTES // 4


def test_a_window_that_consumes_its_list_packs_the_same_samples():
    from arraycal.prepare import prepare
    from arraycal.scenario import load_scenario
    from arraycal.settings import SolveSettings
    from arraycal.simulate import simulate
    from arraycal.starts import window

    from .conftest import ROOT

    passes, truth, _ = simulate(load_scenario(ROOT / "scenarios" / "array24.toml"), None, seed=1)
    opt = SolveSettings().effective()
    starts = dict(zip(truth.ids, truth.pose))
    mine, theirs = prepare(passes), prepare(passes)
    given = list(theirs)
    a, b = window(mine, starts, opt), window(given, starts, opt, consume=True)
    assert given == [] and len(mine) == len(theirs) and len(a) == len(b) > 0
    for x, y in zip(a, b):
        assert x.sensor_id == y.sensor_id and x.pass_name == y.pass_name
        for k in ("time_s", "coil_pose", "b_nT", "dmon_nT"):
            np.testing.assert_array_equal(getattr(x, k), getattr(y, k))


def test_what_a_child_prints_is_not_lost(tmp_path, monkeypatch, deadline):
    # a buffered stream, as a file or pipe is: os._exit would drop a child's buffer
    with open(tmp_path / "out.txt", "w", buffering=1 << 16) as out:
        monkeypatch.setattr("sys.stdout", out)
        forked_map(lambda x: print(f"child {x};", end=""), range(2), 2)
    assert sorted((tmp_path / "out.txt").read_text().split(";")) == ["", "child 0", "child 1"]


def test_a_childs_warnings_reach_the_parents_record(deadline):
    # the CLI records warnings to print them as one line each: a child's own record is lost
    def f(x):
        warnings.warn(f"item {x} is odd", UserWarning, stacklevel=1)
        return x

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        assert forked_map(f, range(3), 2) == [0, 1, 2]
    assert sorted(str(w.message) for w in caught) == [f"item {x} is odd" for x in range(3)]
    assert {w.category for w in caught} == {UserWarning}


def test_a_warning_of_a_category_that_does_not_pickle_still_arrives(deadline):
    class Local(UserWarning):  # made inside a function: pickled by reference, it cannot be
        pass

    def f(x):
        warnings.warn(f"item {x}", Local, stacklevel=1)
        return x

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        assert forked_map(f, range(2), 2) == [0, 1]
    assert sorted(str(w.message) for w in caught) == ["item 0", "item 1"]
