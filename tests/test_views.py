"""Rows of one array taken as they lie (``arraycal.views``), and where that is relied on: the
fluctuation's time base over the reader's readings, the search's gathered rows."""

import numpy as np

from arraycal.passgrid import _stacked
from arraycal.search import _rows_of
from arraycal.views import consecutive


def test_consecutive_rows_of_one_array_are_a_view_of_it_and_anything_else_is_not():
    a = np.arange(60.0).reshape(20, 3).copy()  # (an array of its own, not a view)
    got = consecutive([a[2:5], a[5:9], a[9:9], a[9:12]])
    assert np.shares_memory(got, a)
    np.testing.assert_array_equal(got, a[2:12])
    assert consecutive([a[2:5], a[6:9]]) is None  # a gap
    assert consecutive([a[5:9], a[2:5]]) is None  # out of order
    assert consecutive([a[2:5], a[2:5]]) is None  # the same rows twice
    assert consecutive([a[2:5], a.copy()[5:9]]) is None  # another array's
    assert consecutive([a[::2][:3]]) is None  # not contiguous
    assert consecutive([a]) is None  # the array itself (a view of nothing)


def test_the_time_base_over_the_readers_array_is_a_read_only_view_with_its_values():
    b = np.random.default_rng(0).normal(size=(12, 3))
    parts = [b[0:4], b[4:8], b[8:12]]
    y = _stacked(parts)
    assert np.shares_memory(y, b) and not y.flags.writeable
    np.testing.assert_array_equal(y, np.stack(parts))
    y = _stacked([b[0:4], b[8:12]])
    assert not np.shares_memory(y, b) and y.flags.writeable
    np.testing.assert_array_equal(y, np.stack([b[0:4], b[8:12]]))


def test_the_searchs_rows_are_those_of_the_observations_joined():
    rng = np.random.default_rng(1)

    class Obs:  # what the search reads of ``prepare.Observations``
        def __init__(self, n):
            self.coil_pose, self.b_nT = rng.normal(size=(n, 6)), rng.normal(size=(n, 3))
            self.ampere_turns = rng.normal(size=n)

        def __len__(self):
            return len(self.b_nT)

    obs = [Obs(7), Obs(1), Obs(5)]
    take = _rows_of(obs)
    rows = rng.permutation(13)[:9]
    for name in ("coil_pose", "b_nT", "ampere_turns"):
        whole = np.concatenate([getattr(o, name) for o in obs])
        np.testing.assert_array_equal(take(name, rows), whole[rows])
