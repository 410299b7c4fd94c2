"""The one figure-saving helper: every PNG prb_swim draws is written by :func:`save_figure`.

matplotlib runs on the Agg backend (no display); figures are written atomically (a temporary file
renamed when complete) and always closed, so a failure leaves neither a half-written PNG nor an open
figure behind.

matplotlib is imported at the first use of :data:`plt` (or :func:`pyplot`), not with the package
(~0.5-0.9 s that every CLI command and every spawned pool worker would otherwise pay).
"""
from __future__ import annotations

from prb_swim.core.io import atomic_path

__all__ = ["plt", "pyplot", "save_figure", "DPI"]

DPI = 110


def pyplot():
    """matplotlib.pyplot on the Agg backend (imported, and the backend chosen, at the first call)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot

    return matplotlib.pyplot


class _Pyplot:
    """``plt``: stands for matplotlib.pyplot, importing it at the first attribute access."""

    def __getattr__(self, name):
        return getattr(pyplot(), name)


#: matplotlib.pyplot (Agg), imported lazily: ``plt.subplots(...)`` as usual.
plt = _Pyplot()


def save_figure(fig, path, *, dpi: int = DPI) -> None:
    """Write ``fig`` to ``path`` (PNG) atomically and close it, whatever happens."""
    try:
        with atomic_path(path, ".png") as tmp:
            fig.savefig(tmp, dpi=dpi, format="png")
    finally:
        plt.close(fig)
