"""Figure helpers shared by the studies."""

from __future__ import annotations

from typing import Any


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
