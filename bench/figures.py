"""The benches' figures: matplotlib without a display, and every figure finished and written one way."""

from __future__ import annotations

from pathlib import Path


def pyplot():
    """matplotlib.pyplot on the Agg backend (benches run on machines without a display)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def write(fig, path: Path, title: str | None = None, dpi: int = 120) -> Path:
    """Title (small: it names what produced the figure), tight layout, PNG at `path`, figure closed."""
    import matplotlib.pyplot as plt

    if title:
        fig.suptitle(title, fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=dpi)
    plt.close(fig)
    return path
