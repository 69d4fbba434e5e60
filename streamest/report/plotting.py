"""matplotlib without a screen (the Agg backend), for every figure the reports draw: one place that sets it up."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402  (after the backend is chosen)

__all__ = ["plt", "save"]


def save(fig, path: Path, dpi: int = 110) -> str:
    """Write a figure (tight layout) and close it; its path."""
    fig.tight_layout()
    fig.savefig(path, dpi=dpi)
    plt.close(fig)
    return str(path)
