"""Plots of a run: column positions and chamber pressures over time, p-V loops, convergence."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from .model import Engine


def plot_timeseries(engine: Engine, t: np.ndarray, y: np.ndarray, path: Path, title: str = "") -> None:
    """Column positions (mm) and chamber pressures (bar) against time."""
    config = engine.config
    n_rows = (1 if config.columns else 0) + (1 if config.chambers else 0)
    if n_rows == 0:
        return
    fig, axes = plt.subplots(n_rows, 1, figsize=(9, 3.2 * n_rows), sharex=True, squeeze=False)
    row = 0
    if config.columns:
        ax = axes[row, 0]
        for column in config.columns:
            for branch in column.branches:
                ax.plot(t, 1e3 * y[:, engine.output_index(f"{branch.name}.level")], label=f"{branch.name} level")
        ax.set_ylabel("level from rest (mm)")
        ax.legend(loc="upper right", fontsize=8)
        ax.grid(alpha=0.3)
        row += 1
    if config.chambers:
        ax = axes[row, 0]
        for chamber in config.chambers:
            ax.plot(t, 1e-5 * y[:, engine.output_index(f"{chamber.name}.p")], label=chamber.name)
        ax.set_ylabel("pressure (bar abs)")
        ax.legend(loc="upper right", fontsize=8)
        ax.grid(alpha=0.3)
    axes[-1, 0].set_xlabel("time (s)")
    save_figure(fig, path, title)


def save_figure(fig, path: Path, title: str = "") -> None:
    """The common ending of a plot: the title over the figure (if any), tight layout, PNG at 110 dpi, close."""
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot_pv_loops(engine: Engine, y: np.ndarray, path: Path, works: dict[str, float] | None = None) -> bool:
    """p-V diagram of every variable-volume chamber over the given samples (one cycle)."""
    chambers = [c for c in engine.config.chambers if c.branches]
    if not chambers or len(y) == 0:
        return False
    fig, axes = plt.subplots(1, len(chambers), figsize=(4.5 * len(chambers), 4), squeeze=False)
    for ax, chamber in zip(axes[0], chambers):
        vol = 1e6 * y[:, engine.output_index(f"{chamber.name}.V")]
        pres = 1e-5 * y[:, engine.output_index(f"{chamber.name}.p")]
        ax.plot(vol, pres, lw=1.4)
        label = chamber.name
        if works and chamber.name in works:
            label += f"  (W = {works[chamber.name]:.3g} J)"
        ax.set_title(label, fontsize=10)
        ax.set_xlabel("volume (cm$^3$)")
        ax.set_ylabel("pressure (bar abs)")
        ax.grid(alpha=0.3)
    save_figure(fig, path)
    return True


def plot_convergence(estimates: list[float], path: Path, tolerance: float | None = None) -> None:
    """Estimated distance of the Poincare-section state to the cycle, per cycle."""
    values = np.array([e if np.isfinite(e) else np.nan for e in estimates])
    fig, ax = plt.subplots(figsize=(6, 3.5))
    ax.semilogy(np.arange(1, len(values) + 1), values, ".-", ms=3)
    if tolerance:
        ax.axhline(tolerance, color="k", ls="--", lw=0.8, label="tolerance")
        ax.legend()
    ax.set_xlabel("cycle")
    ax.set_ylabel("estimated distance to cycle")
    ax.grid(alpha=0.3, which="both")
    save_figure(fig, path)


def plot_sweep(frame, path: str, out: Path) -> None:
    """Period, net power and largest Floquet multiplier along a parameter sweep."""
    fig, axes = plt.subplots(3, 1, figsize=(7, 7.5), sharex=True)
    x = frame[path]
    ok = frame["verdict"] == "cycle"
    axes[0].plot(x[ok], 1e3 * frame["period_s"][ok], "o-")
    axes[0].set_ylabel("period (ms)")
    axes[1].plot(x[ok], frame["net_power_w"][ok], "o-")
    axes[1].set_ylabel("net power (W)")
    if "spectral_radius" in frame:
        axes[2].plot(x[ok], frame["spectral_radius"][ok], "o-")
        axes[2].axhline(1.0, color="r", ls="--", lw=0.8)
    axes[2].set_ylabel("max |Floquet multiplier|")
    for xv in x[~ok]:
        for ax in axes:
            ax.axvline(xv, color="0.7", ls=":", lw=1)
    axes[-1].set_xlabel(path)
    for ax in axes:
        ax.grid(alpha=0.3)
    save_figure(fig, out)


def plot_sensitivities(sens, path: Path, title: str = "", n: int = 12) -> None:
    """Horizontal bars of the ``n`` largest elasticities (d ln m / d ln p) of net power and efficiency."""
    figures = [f for f in ("net_power_w", "efficiency") if f in sens.derivatives]
    fig, axes = plt.subplots(1, len(figures), figsize=(6.5 * len(figures), 0.35 * n + 1.5), squeeze=False)
    for ax, figure in zip(axes[0], figures, strict=True):
        largest = sens.largest(figure, n)[::-1]
        ax.barh([name for name, _ in largest], [value for _, value in largest],
                color=["tab:red" if value < 0 else "tab:blue" for _, value in largest])
        ax.axvline(0.0, color="k", lw=0.8)
        ax.set_xlabel(f"elasticity of {figure}  (d ln m / d ln p)")
        ax.tick_params(axis="y", labelsize=8)
    save_figure(fig, path, title)
