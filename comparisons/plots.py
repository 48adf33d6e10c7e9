"""Figure helpers shared by the studies: a new figure, its caption and file, field panels.

Every study figure carries, as its caption, what it shows and the command that regenerates
it (`save_figure`), so a figure found on its own says where it came from.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

CAPTION_SIZE = 8


def _pyplot() -> Any:
    # pyplot is imported when a figure is drawn, not with the study modules: it is slow to
    # import and chooses a plotting backend, which the modules' other users never need.
    import matplotlib.pyplot as plt

    return plt


def new_figure(*args: Any, **kwargs: Any) -> tuple[Any, Any]:
    """A figure and its axes: `matplotlib.pyplot.subplots` with the same arguments."""
    return _pyplot().subplots(*args, **kwargs)


def save_figure(
    fig: Any, out: Path, caption: str, command: str, *, axis: Any = None, dpi: int = 130
) -> Path:
    """Caption the figure (above it, or as the title of `axis` when given) with `caption`
    and the command that regenerates it, write it to `out` and close it."""
    text = f"{caption} Regenerate: {command}"
    if axis is None:
        fig.suptitle(text, fontsize=CAPTION_SIZE)
    else:
        axis.set_title(text, fontsize=CAPTION_SIZE)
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
