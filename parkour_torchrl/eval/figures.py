"""The one way the evaluation writes a figure: lay it out, make its folder, save it, close it."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any


def save_figure(fig: Any, path: str | os.PathLike, *, dpi: int = 110, bbox_inches: str | None = None,
                **layout: Any) -> Path:
    """Write matplotlib figure ``fig`` to ``path`` (its folder created) and close it; returns the path.

    Args:
        fig: the figure.
        path: the image file.
        dpi: its resolution.
        bbox_inches: ``"tight"`` grows the image to a legend outside the axes.
        **layout: keyword arguments of ``fig.tight_layout`` (``h_pad``, ...).

    Examples:
        >>> import matplotlib
        >>> matplotlib.use("Agg")
        >>> import matplotlib.pyplot as plt, tempfile, pathlib
        >>> fig, ax = plt.subplots()
        >>> path = save_figure(fig, pathlib.Path(tempfile.mkdtemp()) / "plots" / "one.png")
        >>> path.name, path.exists(), plt.fignum_exists(fig.number)
        ('one.png', True, False)
    """
    import matplotlib.pyplot as plt

    fig.tight_layout(**layout)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=dpi, bbox_inches=bbox_inches)
    plt.close(fig)
    return path


__all__ = ["save_figure"]
