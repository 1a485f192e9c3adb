"""Plots of a calibration: for every record and channel, measured (solid) and model (dashed) as in the seed
paper's figures, with the residuals below."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from ..plots import save_figure

_DISPLAY = {"m": (1e3, "mm"), "Pa": (1e-3, "kPa"), "K": (1.0, "K"), "m/s": (1e3, "mm/s")}


def plot_record_fit(fit, path: Path, title: str = "") -> None:
    channels = list(fit.data)
    fig, axes = plt.subplots(2 * len(channels), 1, figsize=(10, 3.6 * len(channels)), sharex=True,
                             gridspec_kw={"height_ratios": [3, 1] * len(channels)}, squeeze=False)
    for k, ch in enumerate(channels):
        scale, unit = _DISPLAY.get(fit.units[ch], (1.0, fit.units[ch]))
        ax, axr = axes[2 * k, 0], axes[2 * k + 1, 0]
        ax.plot(fit.t, scale * fit.data[ch], "-", lw=0.9, color="C0", label="measured")
        ax.plot(fit.t, scale * fit.model[ch], "--", lw=1.3, color="C3", label="model (calibrated)")
        ax.set_ylabel(f"{ch} ({unit})")
        ax.legend(loc="upper right", fontsize=8)
        ax.grid(alpha=0.3)
        res = scale * fit.residual[ch]
        sigma = scale * fit.noise[ch]
        axr.plot(fit.t, res, ".", ms=1.5, color="C0")
        axr.axhline(0.0, color="k", lw=0.6)
        for s in (-2 * sigma, 2 * sigma):
            axr.axhline(s, color="0.5", lw=0.6, ls=":")
        rms = float(np.sqrt(np.nanmean(fit.residual[ch] ** 2))) * scale
        axr.set_ylabel(f"residual ({unit})", fontsize=8)
        axr.set_title(f"RMS {rms:.3g} {unit} (noise {sigma:.3g} {unit}; dotted: +-2 sigma)", fontsize=8, loc="left")
        axr.grid(alpha=0.3)
    axes[-1, 0].set_xlabel("time (s)")
    save_figure(fig, path, title)
