"""The survey map's sensor labels: one collection of glyph outlines, each above right of its
sensor, in points whatever the figure's resolution."""

import io

import numpy as np

from arraycal.plots import labels, plt


def _ink(dpi):
    fig, ax = plt.subplots(figsize=(2, 2), dpi=50)
    ax.set_xlim(0, 10)
    ax.set_ylim(0, 10)
    ax.set_axis_off()
    glyphs = labels(ax, ["A1", "B22"], [(2.0, 2.0), (6.0, 6.0)])
    buf = io.BytesIO()
    fig.savefig(buf, dpi=dpi, format="png")
    plt.close(fig)
    buf.seek(0)
    img = plt.imread(buf)[..., :3].mean(axis=2)
    return glyphs, np.argwhere(img < 0.5)  # (row, column) of dark pixels


def test_labels_are_one_collection_above_right_of_their_points():
    glyphs, ink = _ink(dpi=100)
    assert len(glyphs.get_paths()) == 2
    np.testing.assert_array_equal(glyphs.get_offsets(), [[2.0, 2.0], [6.0, 6.0]])
    # 200 px square, data 0-10: the points at pixels x 40 and 120 (rows 160 and 80)
    near_a = ink[(ink[:, 1] < 100) & (ink[:, 0] > 110)]
    assert near_a.size and near_a[:, 1].min() >= 40 and near_a[:, 0].max() <= 160
    near_b = ink[(ink[:, 1] >= 100) & (ink[:, 0] <= 110)]
    assert near_b.size and near_b[:, 1].min() >= 120 and near_b[:, 0].max() <= 80


def test_labels_keep_their_size_in_points_at_any_resolution():
    heights = []
    for dpi in (72, 144):
        _, ink = _ink(dpi)
        a = ink[ink[:, 1] < ink[:, 1].min() + 0.3 * dpi]  # "A1" alone
        heights.append(np.ptp(a[:, 0]) / dpi * 72)  # points
    assert abs(heights[0] - heights[1]) < 1.5
    assert 3 < heights[1] < 9  # 7-point text: cap height about 5 points
