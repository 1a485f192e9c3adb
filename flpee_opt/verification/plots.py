"""The figure of a verification case: one PNG, one panel per compared signal, the model against its
reference (matplotlib, no pyplot state)."""

from __future__ import annotations

from pathlib import Path

from .results import CaseResult


def plot_case(result: CaseResult, path: str | Path) -> None:
    """One PNG: the model against its reference, one panel per compared signal."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    n = max(len(result.panels), 1)
    fig = Figure(figsize=(7.5, 3.2 * n))
    FigureCanvasAgg(fig)
    axes = fig.subplots(n, 1, squeeze=False)[:, 0]
    for ax, panel in zip(axes, result.panels):
        for curve in panel.curves:
            marker_only = curve.style in ("o", ".", "x", "s")
            ax.plot(curve.x, curve.y, curve.style, label=curve.label, ms=4 if marker_only else None,
                    lw=1.2)
        for y, label in panel.hlines:
            ax.axhline(y, color="grey", lw=0.8, ls="-.", label=label or None)
        ax.set_title(panel.title, fontsize=10)
        ax.set_xlabel(panel.xlabel)
        ax.set_ylabel(panel.ylabel)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    status = "PASS" if result.passed else "FAIL"
    fig.suptitle(f"{result.name} ({status})", fontsize=11)
    fig.tight_layout()
    fig.savefig(str(path), dpi=110)
