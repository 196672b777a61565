"""passgrid.Backgrounds.at: a sensor's background at some of its samples is the whole
background's there, whichever selections came before (one is made once for every sensor)."""

from types import SimpleNamespace

import numpy as np

from arraycal.passgrid import Backgrounds


def test_background_at_samples_is_the_whole_ones_there_whatever_came_before():
    t = np.arange(16.0)
    curves = {
        "a": (np.array([0.0, 15.0]), np.array([[0.0, 0.0, 0.0], [15.0, 30.0, 45.0]])),
        "b": (np.array([3.0, 9.0]), np.array([[1.0, 2.0, 3.0], [-5.0, 4.0, 0.5]])),
    }
    slow, maps = (
        np.random.default_rng(1).normal(size=(16, 3)),
        {
            "a": np.eye(3) * 2.0,
            "b": np.arange(9.0).reshape(3, 3),
        },
    )
    g = SimpleNamespace(t=t, times={"a": t, "b": t})
    bg = Backgrounds(g, curves, slow, maps)
    mask = np.zeros(16, bool)
    mask[0] = True  # the same bytes as the int64 index [1]
    selections = [mask, np.array([1]), mask, np.array([2, 3]), np.array([2, 0, 3, 0], np.int32)]
    selections += [t > 7, t > 7, t < 4]
    for sid in ("a", "b"):
        for where in selections:
            np.testing.assert_allclose(bg.at(sid, where), bg[sid][where], rtol=0, atol=1e-12)
