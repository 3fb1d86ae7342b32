"""The figures of a campaign's reports: matplotlib on Agg, and saving a figure inside the output folder."""

from __future__ import annotations

from pathlib import Path


def pyplot():
    """Return matplotlib.pyplot on the Agg backend (no display needed)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def save_figure(plt, fig, out: Path, name: str, tight_layout: bool = True, **savefig) -> str:
    """Save the figure as ``out/name`` (110 dpi), close it and return the name.

    Raises ValueError (the figure closed, nothing written) if ``out/name`` is not a file directly in ``out``.
    """
    path = Path(out) / name
    if Path(name).name != name or path.resolve().parent != Path(out).resolve():
        plt.close(fig)
        raise ValueError(f"a plot's file name must be a plain name in the output folder {out}, got {name!r}")
    if tight_layout:
        fig.tight_layout()
    fig.savefig(path, dpi=110, **savefig)
    plt.close(fig)
    return name
