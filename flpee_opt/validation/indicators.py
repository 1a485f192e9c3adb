"""The paper's validation indicators, computed from one sampled signal ``(t, y)``.

The same functions are applied to a measured channel and to the model's prediction of that channel
(sampled at the record's instants and passed through the same sensor model), with the same settings, so
the two values differ only by what the model gets wrong (and the measurement noise).

Definitions (all SI; ``T`` a period, cycles delimited by rising mid-level crossings of a position signal):

* **cycle boundaries** ``c_0 < c_1 < ...``: the rising crossings of the mid level
  ``m = (q_95 + q_05) / 2`` (5 % and 95 % quantiles of the signal in the window), detected with a
  hysteresis ``h`` (a crossing counts once the signal has been below ``m - h`` and then rises above
  ``m + h``); the crossing instant is the root of a least-squares line through the samples within
  +-2 samples of the first sample above ``m`` (less sensitive to noise than two-point interpolation).
* **frequency** ``f = 1 / mean(T_i)``, ``T_i = c_{i+1} - c_i``; its per-cycle values are ``1 / T_i``.
* **top / bottom end-stroke positions** of cycle ``i``: the vertex of a least-squares parabola through the
  samples within +-``extremum_window * T`` of the largest (smallest) sample of ``[c_i, c_{i+1})`` (of the
  signal smoothed by a 5-sample moving average, to place the window); the indicator is the mean over the
  cycles.  A parabola vertex rather than the largest sample: the largest of noisy samples is biased by
  about +2 standard deviations of the noise.
* **stroke** of cycle ``i`` = top_i - bottom_i.
* **minimum / maximum** of a pressure (or any) channel: as the end-stroke positions; **mean**: the time
  average ``integral y dt / T_i`` over the cycle (trapezoidal, end values interpolated).  The cycle mean
  of a power channel is the delivered power.
* **rate of rise** of a pressure during start-up: the slope of the least-squares straight line through
  the cycle means (at the cycle mid-times) of the cycles that lie inside the rise window; its standard
  error is that of the regression slope.  Without cycles (an engine that does not run), the slope of the
  line through the raw samples.

Every indicator carries its per-cycle values: ``scatter`` is their sample standard deviation (the
engine's own cycle-to-cycle scatter, including the noise's contribution) and ``std_error`` =
``scatter / sqrt(n)`` the standard error of the mean.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from itertools import pairwise

import numpy as np


class IndicatorError(ValueError):
    """An indicator cannot be computed from the signal (too short, no cycles, ...)."""


@dataclass
class Indicator:
    """One indicator value with its per-cycle values and statistics (SI)."""

    name: str  # e.g. 'frequency', 'top', 'bottom', 'stroke', 'min', 'max', 'mean', 'rate_of_rise'
    value: float
    unit: str  # SI unit string
    per_cycle: np.ndarray = field(default_factory=lambda: np.zeros(0))
    std_error: float = math.nan
    scatter: float = math.nan  # cycle-to-cycle standard deviation

    @property
    def n(self) -> int:
        return len(self.per_cycle)

    def as_dict(self) -> dict:
        return {"value": self.value, "unit": self.unit, "n_cycles": self.n, "scatter": self.scatter,
                "std_error": self.std_error}


def _stats(name: str, values: np.ndarray, unit: str, value: float | None = None) -> Indicator:
    values = np.asarray(values, dtype=float)
    n = len(values)
    scatter = float(np.std(values, ddof=1)) if n > 1 else math.nan
    mean = float(np.mean(values)) if value is None else float(value)
    return Indicator(name, mean, unit, values, scatter / math.sqrt(n) if n > 1 else math.nan, scatter)


def mid_level(y: np.ndarray) -> tuple[float, float]:
    """(mid level, half range) from the 5 % and 95 % quantiles."""
    lo, hi = np.quantile(y, [0.05, 0.95])
    return float(0.5 * (lo + hi)), float(0.5 * (hi - lo))


def rising_crossings(t: np.ndarray, y: np.ndarray, hysteresis: float, level: float | None = None,
                     fit_half: int = 2) -> np.ndarray:
    """Instants of the rising crossings of ``level`` (default: the mid level) with ``hysteresis`` (see the
    module docstring).  Returns an empty array when the signal never swings across ``level +- hysteresis``."""
    t = np.asarray(t, dtype=float)
    y = np.asarray(y, dtype=float)
    if level is None:
        level = mid_level(y)[0]
    out = []
    armed = False
    first_above = None
    n = len(y)
    for k in range(n):
        v = y[k]
        if v < level - hysteresis:
            armed, first_above = True, None
        elif armed:
            if first_above is None and v >= level:
                first_above = k
            if v > level + hysteresis:
                j = first_above if first_above is not None else k
                lo, hi = max(j - fit_half - 1, 0), min(j + fit_half, n - 1)
                tt, yy = t[lo:hi + 1], y[lo:hi + 1]
                if len(tt) >= 2:
                    slope, icpt = np.polyfit(tt - t[j], yy, 1)
                    tc = t[j] + (level - icpt) / slope if slope > 0 else t[j]
                    tc = min(max(tc, t[max(j - 1, 0)]), t[j])
                    out.append(float(tc))
                armed, first_above = False, None
    return np.array(out)


def _moving_average(y: np.ndarray, width: int = 5) -> np.ndarray:
    if len(y) < width:
        return y
    kernel = np.ones(width) / width
    pad = width // 2
    return np.convolve(np.pad(y, pad, mode="edge"), kernel, mode="valid")


def local_extremum(t: np.ndarray, y: np.ndarray, centre: int, half_window: float, kind: str) -> float:
    """Vertex of the least-squares parabola through the samples within +-``half_window`` (s) of sample
    ``centre`` (``kind`` 'max' or 'min'); the extreme sample itself if the parabola opens the wrong way or
    has fewer than 3 samples."""
    tc = t[centre]
    sel = np.abs(t - tc) <= half_window + 1e-12
    if sel.sum() < 3:
        return float(y[centre])
    tt, yy = t[sel] - tc, y[sel]
    a, b, c = np.polyfit(tt, yy, 2)
    if (kind == "max" and a >= 0) or (kind == "min" and a <= 0):
        return float(np.max(yy) if kind == "max" else np.min(yy))
    tv = -b / (2 * a)
    if abs(tv) > half_window:  # vertex outside the window: the window's best value
        tv = math.copysign(half_window, tv)
    return float(c + b * tv + a * tv * tv)


def cycle_extrema(t: np.ndarray, y: np.ndarray, bounds: np.ndarray, extremum_window: float
                  ) -> tuple[np.ndarray, np.ndarray]:
    """Per-cycle maxima and minima (parabola vertices) between consecutive ``bounds``."""
    smooth = _moving_average(y)
    tops, bottoms = [], []
    for a, b in pairwise(bounds):
        idx = np.where((t >= a) & (t < b))[0]
        if len(idx) < 3:
            continue
        half = extremum_window * (b - a)
        k_max = idx[int(np.argmax(smooth[idx]))]
        k_min = idx[int(np.argmin(smooth[idx]))]
        tops.append(local_extremum(t, y, k_max, half, "max"))
        bottoms.append(local_extremum(t, y, k_min, half, "min"))
    return np.array(tops), np.array(bottoms)


def cycle_means(t: np.ndarray, y: np.ndarray, bounds: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(cycle mid-times, time averages of y over each cycle between consecutive ``bounds``)."""
    mids, means = [], []
    for a, b in pairwise(bounds):
        idx = np.where((t > a) & (t < b))[0]
        if len(idx) < 2:
            continue
        ya, yb = np.interp([a, b], t, y)
        tt = np.concatenate([[a], t[idx], [b]])
        yy = np.concatenate([[ya], y[idx], [yb]])
        means.append(float(np.trapezoid(yy, tt) / (b - a)))
        mids.append(0.5 * (a + b))
    return np.array(mids), np.array(means)


def frequency(bounds: np.ndarray) -> Indicator:
    """Frequency from the cycle boundaries: 1 / mean period (Hz); per-cycle values 1 / T_i."""
    if len(bounds) < 2:
        raise IndicatorError("fewer than two cycle boundaries: no period")
    periods = np.diff(bounds)
    ind = _stats("frequency", 1.0 / periods, "Hz", value=1.0 / float(np.mean(periods)))
    return ind


def position_indicators(t: np.ndarray, y: np.ndarray, bounds: np.ndarray, extremum_window: float = 0.05,
                        unit: str = "m") -> dict[str, Indicator]:
    """frequency, top, bottom and stroke of a position (level) signal over the cycles ``bounds``."""
    tops, bottoms = cycle_extrema(t, y, bounds, extremum_window)
    if len(tops) == 0:
        raise IndicatorError("no complete cycle in the window")
    return {"frequency": frequency(bounds), "top": _stats("top", tops, unit),
            "bottom": _stats("bottom", bottoms, unit), "stroke": _stats("stroke", tops - bottoms, unit)}


def signal_indicators(t: np.ndarray, y: np.ndarray, bounds: np.ndarray, extremum_window: float = 0.06,
                      unit: str = "Pa", which: tuple[str, ...] = ("min", "max", "mean")) -> dict[str, Indicator]:
    """Per-cycle minimum, maximum and time average of a signal (pressure, power, ...)."""
    out: dict[str, Indicator] = {}
    if "min" in which or "max" in which:
        tops, bottoms = cycle_extrema(t, y, bounds, extremum_window)
        if len(tops) == 0:
            raise IndicatorError("no complete cycle in the window")
        if "min" in which:
            out["min"] = _stats("min", bottoms, unit)
        if "max" in which:
            out["max"] = _stats("max", tops, unit)
    if "mean" in which:
        _, means = cycle_means(t, y, bounds)
        if len(means) == 0:
            raise IndicatorError("no complete cycle in the window")
        out["mean"] = _stats("mean", means, unit)
    return out


def rate_of_rise(t: np.ndarray, y: np.ndarray, bounds: np.ndarray | None, window: tuple[float, float],
                 unit: str = "Pa/s") -> Indicator:
    """Slope of the least-squares line through the cycle means inside ``window`` (s), with the regression's
    standard error; per-cycle values are the slopes between consecutive cycle means.  Without at least 3
    cycles in the window: the slope through the raw samples of the window."""
    lo, hi = window
    if bounds is not None and len(bounds) >= 2:
        inside = bounds[(bounds >= lo - 1e-12) & (bounds <= hi + 1e-12)]
        mids, means = cycle_means(t, y, inside) if len(inside) >= 2 else (np.zeros(0), np.zeros(0))
    else:
        mids, means = np.zeros(0), np.zeros(0)
    if len(means) < 3:
        sel = (t >= lo) & (t <= hi)
        mids, means = t[sel], y[sel]
        if len(means) < 3:
            raise IndicatorError(f"rate of rise: fewer than 3 samples in [{lo:g}, {hi:g}] s")
    slope, icpt = np.polyfit(mids, means, 1)
    resid = means - (slope * mids + icpt)
    n = len(means)
    sxx = float(np.sum((mids - mids.mean()) ** 2))
    se = math.sqrt(float(np.sum(resid ** 2)) / (n - 2) / sxx) if n > 2 and sxx > 0 else math.nan
    per = np.diff(means) / np.diff(mids) if n > 1 else np.zeros(0)
    scatter = float(np.std(per, ddof=1)) if len(per) > 1 else math.nan
    return Indicator("rate_of_rise", float(slope), unit, per, se, scatter)


def fold(t: np.ndarray, y: np.ndarray, bounds: np.ndarray, n_phase: int = 100
         ) -> tuple[np.ndarray, np.ndarray]:
    """Cycles folded on their own period: (phase grid in [0, 1), array cycles x phase of y)."""
    phase = np.arange(n_phase) / n_phase
    rows = []
    for a, b in pairwise(bounds):
        rows.append(np.interp(a + phase * (b - a), t, y))
    return phase, np.array(rows).reshape(-1, n_phase)
