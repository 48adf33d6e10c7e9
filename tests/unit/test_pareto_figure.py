"""The Pareto figure: which points it names, and that the names do not overlap.

Synthetic points only (no solver runs).
"""

import math

import matplotlib.pyplot as plt
import pytest
from matplotlib.text import Text

from comparisons.plots import PointLabel, new_figure, place_point_labels
from comparisons.studies import convergence as conv
from comparisons.studies import pareto


def test_labelled_points_are_the_front_and_each_familys_best():
    #          0    1    2    3    4    5    6    7     8
    times = [1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 2.5, 7.0, math.nan]
    errors = [9.0, 5.0, 6.0, 8.0, 1.0, 7.0, 5.0, 7.0, 0.01]
    families = ["a", "a", "b", "b", "c", "c", "b", "b", "c"]
    # Front: 0 (fastest), 1 (5.0 at 2 s), 4 (1.0 at 5 s); 6 has 1's error but is slower.
    assert pareto.pareto_front(times, errors) == [0, 1, 4]
    # Best of each family: a -> 1 (on the front), b -> 6 (5.0: lowest of 2, 3, 6, 7),
    # c -> 4 (8 has the lowest error but no time, so it is never named).
    assert pareto.labelled_points(times, errors, families) == [0, 1, 4, 6]


def test_labelled_points_of_equal_errors_names_the_faster():
    times = [3.0, 1.0, 2.0]
    errors = [2.0, 1.0, 2.0]
    # Front: 1 alone (fastest and most accurate); family "x" has 0 and 2 at the same error,
    # of which 2 is faster.
    assert pareto.pareto_front(times, errors) == [1]
    assert pareto.labelled_points(times, errors, ["x", "y", "x"]) == [1, 2]


def test_labelled_points_rejects_a_family_list_of_another_length():
    with pytest.raises(pareto.StudyError, match="families: 1 names for 2 points"):
        pareto.labelled_points([1.0, 2.0], [2.0, 1.0], ["a"])


def test_family_and_point_name():
    mps = {"solver": "mps", "arrangement": "lattice", "particles": 2500}
    assert pareto.family({**mps, "variant": ""}) == "MPS (b) lattice"
    series = {**mps, "variant": conv.SERIES_VARIANT}
    assert pareto.family(series) == f"MPS (b) lattice {conv.SERIES_VARIANT}"
    assert pareto.family({**mps, "variant": "courant 0.1"}) == pareto.OPTION_VARIANTS
    assert pareto.point_name({**mps, "variant": "courant 0.1"}) == (
        "MPS (b) lattice courant 0.1, N = 2,500"
    )
    grid = {"solver": "fipy", "arrangement": "", "variant": "", "grid": 200}
    assert pareto.family(grid) == "fipy"
    assert pareto.point_name(grid) == "fipy 200 x 200"


def _boxes_overlap(a, b) -> bool:
    return min(a.x1, b.x1) > max(a.x0, b.x0) and min(a.y1, b.y1) > max(a.y0, b.y0)


def test_placed_labels_do_not_overlap_each_other_or_leave_the_axis():
    fig, ax = new_figure(figsize=(6.0, 4.0))
    # A crowded cluster: ten points within a factor 1.3 in time and error.
    xs = [1.0 + 0.03 * k for k in range(10)]
    ys = [1.0 + 0.025 * ((3 * k) % 10) for k in range(10)]
    ax.scatter(xs, ys, s=30)
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlim(0.3, 4.0)
    ax.set_ylim(0.3, 4.0)
    labels = [PointLabel(x, y, f"run {k}, N = 2,500") for k, (x, y) in enumerate(zip(xs, ys))]
    placed = place_point_labels(ax, labels)
    fig.canvas.draw()  # an annotation's text moves to its place when drawn
    renderer = fig.canvas.get_renderer()
    # The text's own box (an annotation's extent also holds its leader line).
    boxes = [Text.get_window_extent(a, renderer) for a in placed]
    frame = ax.get_window_extent(renderer)
    for i, box in enumerate(boxes):
        assert frame.x0 <= box.x0 and box.x1 <= frame.x1 and frame.y0 <= box.y0
        assert box.y1 <= frame.y1
        for other in boxes[i + 1 :]:
            assert not _boxes_overlap(box, other)
    plt.close(fig)
