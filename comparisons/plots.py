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


def style_unit_panel(ax: Any, title: str, *, bottom: bool, left: bool, size: int = 9) -> None:
    """A square field panel of the unit box: equal aspect, title, axis labels on the edges."""
    ax.set_aspect("equal")
    ax.set_xlim(0, 1)
    ax.set_ylim(0, 1)
    ax.set_title(title, fontsize=size)
    ax.tick_params(labelsize=size - 2)
    if bottom:
        ax.set_xlabel("x (nondimensional)", fontsize=size - 1)
    if left:
        ax.set_ylabel("y (nondimensional)", fontsize=size - 1)
