"""Figure helpers shared by the studies: a new figure, its caption and file, field panels,
labels beside scatter points that do not overlap.

Every study figure carries, as its caption, what it shows and the command that regenerates
it (`save_figure`), so a figure found on its own says where it came from.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

CAPTION_SIZE = 8
POINT_LABEL_SIZE = 7


@dataclass(frozen=True)
class PointLabel:
    """A text to write beside the data point (x, y) of a figure's axis, joined to it by a
    leader line of `color` (the point's marker colour ties the two together)."""

    x: float
    y: float
    text: str
    color: Any = "0.35"


def _pyplot() -> Any:
    # pyplot is imported when a figure is drawn, not with the study modules: it is slow to
    # import and chooses a plotting backend, which the modules' other users never need.
    import matplotlib.pyplot as plt

    return plt


def new_figure(*args: Any, **kwargs: Any) -> tuple[Any, Any]:
    """A figure and its axes: `matplotlib.pyplot.subplots` with the same arguments."""
    return _pyplot().subplots(*args, **kwargs)


def save_figure(
    fig: Any,
    out: Path,
    caption: str,
    command: str,
    *,
    axis: Any = None,
    dpi: int = 130,
    point_labels: Sequence[PointLabel] = (),
) -> Path:
    """Caption the figure (above it, or as the title of `axis` when given) with `caption`
    and the command that regenerates it, write it to `out` and close it.

    `point_labels` are written beside their points on `axis` (`place_point_labels`), after
    the caption, so that they are placed on the figure's final layout."""
    text = f"{caption} Regenerate: {command}"
    if axis is None:
        fig.suptitle(text, fontsize=CAPTION_SIZE)
    else:
        axis.set_title(text, fontsize=CAPTION_SIZE)
    if point_labels:
        if axis is None:
            raise ValueError("point_labels: given without the axis they belong to (axis=None)")
        fig.set_dpi(dpi)  # placed in the pixels of the written file
        place_point_labels(axis, point_labels)
    fig.savefig(out, dpi=dpi)
    _pyplot().close(fig)
    return out


def field_panels(rows: int, columns: int, panel: float, margin: float) -> tuple[Any, Any]:
    """A figure of rows x columns unit-box field panels, `panel` inches square each and
    `margin` inches wider for the colour bar, and its axes as a 2-d array."""
    return new_figure(
        rows,
        columns,
        figsize=(panel * columns + margin, panel * rows + 0.6),
        constrained_layout=True,
        squeeze=False,
    )


def style_unit_panel(axes: Any, row: int, col: int, title: str, size: int = 9) -> None:
    """Panel (row, col) of `field_panels` as a square field of the unit box: equal aspect,
    title, axis labels on the bottom row and the left column only."""
    ax = axes[row, col]
    ax.set_aspect("equal")
    ax.set_xlim(0, 1)
    ax.set_ylim(0, 1)
    ax.set_title(title, fontsize=size)
    ax.tick_params(labelsize=size - 2)
    if row == axes.shape[0] - 1:
        ax.set_xlabel("x (nondimensional)", fontsize=size - 1)
    if col == 0:
        ax.set_ylabel("y (nondimensional)", fontsize=size - 1)


def grid_field_image(ax: Any, ds: Any, name: str, k: int, cmap: str) -> Any:
    """Field `name` of a grid run at snapshot `k` as cells on the 0 to 1 colour range that T
    and C share; the image, for a colour bar."""
    return ax.pcolormesh(
        ds["x"].values,
        ds["y"].values,
        ds[name].values[k],
        cmap=cmap,
        vmin=0.0,
        vmax=1.0,
        shading="nearest",
    )


# Where a point's label may go, tried in this order: offsets in points from the point, on
# rings nearest first, each ring in eight directions (right-hand and upper sides first: the
# usual reading place). The first ring leaves room for a visible leader line past a marker.
_LABEL_RINGS = (10.0, 18.0, 28.0, 42.0, 58.0, 76.0)
_LABEL_DIRECTIONS = (
    (1.0, 1.0),
    (1.0, -1.0),
    (-1.0, 1.0),
    (-1.0, -1.0),
    (1.0, 0.0),
    (-1.0, 0.0),
    (0.0, 1.0),
    (0.0, -1.0),
)
_LABEL_PAD = 2.0  # pixels kept clear around every label box
# A leader is checked for crossings from its label to this far (points) from its point:
# clear of its own point's marker (the Pareto front's rings, 90 pt^2, reach 4.7 pt from
# their centre).
_LEADER_CLEAR = 8.0
_CROSSING = 50.0  # the cost, in square pixels, of a line through a label or a leader crossing
_ALIGN = {-1.0: ("right", "top"), 0.0: ("center", "center"), 1.0: ("left", "bottom")}


def place_point_labels(ax: Any, labels: Sequence[PointLabel]) -> list[Any]:
    """Write each label beside its point on `ax`, joined to it by a leader line, where it
    overlaps no other label, text, marker, line, legend or the axis edge, and its leader
    crosses no marker, label or other leader; where every tried place fails that, the place
    that fails least. The axis' scales, limits and legend must be final (the places are
    measured in display pixels of the laid-out figure). Returns the annotations."""
    from matplotlib.path import Path as MplPath
    from matplotlib.transforms import Bbox

    fig = ax.figure
    fig.canvas.draw()
    renderer = fig.canvas.get_renderer()
    px = fig.dpi / 72.0
    frame = ax.get_window_extent(renderer)
    boxes: list[Any] = [ax.get_legend().get_window_extent(renderer)] if ax.get_legend() else []
    boxes += [text.get_window_extent(renderer) for text in ax.texts]
    for collection in ax.collections:
        offsets = collection.get_offsets()
        sizes = collection.get_sizes()
        if len(offsets) == 0 or len(sizes) == 0:
            continue
        centres = collection.get_offset_transform().transform(offsets)
        for k, (cx, cy) in enumerate(centres):
            if not (math.isfinite(cx) and math.isfinite(cy)):
                continue
            half = 0.5 * math.sqrt(sizes[k % len(sizes)]) * px
            boxes.append(Bbox.from_extents(cx - half, cy - half, cx + half, cy + half))
    paths = [
        MplPath(line.get_transform().transform(line.get_xydata()))
        for line in ax.lines
        if len(line.get_xydata()) >= 2
    ]
    leaders: list[Any] = []
    placed = []
    for label in labels:
        probe = ax.text(0.0, 0.0, label.text, fontsize=POINT_LABEL_SIZE)
        extent = probe.get_window_extent(renderer)
        probe.remove()
        width, height = extent.width, extent.height
        px0, py0 = ax.transData.transform((label.x, label.y))
        best = None
        for ring in _LABEL_RINGS:
            for dx, dy in _LABEL_DIRECTIONS:
                norm = math.hypot(dx, dy)
                ux, uy = dx / norm, dy / norm
                anchor = (px0 + ring * ux * px, py0 + ring * uy * px)
                x0 = anchor[0] - (width if dx < 0 else width / 2 if dx == 0 else 0.0)
                y0 = anchor[1] - (height if dy < 0 else height / 2 if dy == 0 else 0.0)
                box = Bbox.from_bounds(x0, y0, width, height).padded(_LABEL_PAD)
                # The leader as far as it runs clear of its own point's marker.
                clear = (px0 + _LEADER_CLEAR * ux * px, py0 + _LEADER_CLEAR * uy * px)
                leader = MplPath([anchor, clear])
                cost = _overlap_cost(box, frame, boxes, paths + leaders) + _crossing_cost(
                    leader, boxes, leaders
                )
                if best is None or cost < best[0]:
                    best = (cost, dx, dy, ring * ux, ring * uy, box, leader)
                if cost == 0.0:
                    break
            if best[0] == 0.0:
                break
        _, dx, dy, ox, oy, box, leader = best
        annotation = ax.annotate(
            label.text,
            (label.x, label.y),
            xytext=(ox, oy),
            textcoords="offset points",
            fontsize=POINT_LABEL_SIZE,
            ha=_ALIGN[dx][0],
            va=_ALIGN[dy][1],
            arrowprops={
                "arrowstyle": "-",
                "lw": 0.8,
                "color": label.color,
                "shrinkA": 0,
                "shrinkB": 3,
            },
        )
        annotation.set_in_layout(False)  # placed on the layout; must not change it
        placed.append(annotation)
        boxes.append(box)
        leaders.append(leader)
    return placed


def _overlap_cost(box: Any, frame: Any, boxes: list[Any], paths: list[Any]) -> float:
    """How badly a label box sits: pixels outside the axis frame, pixel area shared with
    other boxes, and _CROSSING for every line it crosses."""
    inside = max(0.0, min(box.x1, frame.x1) - max(box.x0, frame.x0)) * max(
        0.0, min(box.y1, frame.y1) - max(box.y0, frame.y0)
    )
    cost = 4.0 * (box.width * box.height - inside)  # leaving the frame is the worst
    for other in boxes:
        cost += max(0.0, min(box.x1, other.x1) - max(box.x0, other.x0)) * max(
            0.0, min(box.y1, other.y1) - max(box.y0, other.y0)
        )
    cost += _CROSSING * sum(path.intersects_bbox(box, filled=False) for path in paths)
    return cost


def _crossing_cost(leader: Any, boxes: list[Any], leaders: list[Any]) -> float:
    """How badly a leader line runs: _CROSSING for every marker, label or other leader it
    crosses."""
    crossed = sum(leader.intersects_bbox(box, filled=False) for box in boxes)
    crossed += sum(leader.intersects_path(other, filled=False) for other in leaders)
    return _CROSSING * crossed
