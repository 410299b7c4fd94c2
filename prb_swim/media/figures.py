"""The one figure-saving helper: every PNG prb_swim draws is written by :func:`save_figure`.

matplotlib runs on the Agg backend (no display); figures are written atomically (a temporary file
renamed when complete) and always closed, so a failure leaves neither a half-written PNG nor an open
figure behind.
"""
from __future__ import annotations

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from prb_swim.core.io import atomic_path  # noqa: E402

__all__ = ["plt", "save_figure", "DPI"]

DPI = 110


def save_figure(fig, path, *, dpi: int = DPI) -> None:
    """Write ``fig`` to ``path`` (PNG) atomically and close it, whatever happens."""
    try:
        with atomic_path(path, ".png") as tmp:
            fig.savefig(tmp, dpi=dpi, format="png")
    finally:
        plt.close(fig)
