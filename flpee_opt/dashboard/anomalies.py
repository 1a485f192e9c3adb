"""Anomaly rules applied to a record as its samples arrive.

Each rule looks only at the samples and the record's metadata (and, for the cylinder rule, the rig's
engine file); every flag names the channel, the time (first and last sample concerned) and the rule.

========== ====================================================================================================
rule       fires when
========== ====================================================================================================
timestamp  a time is repeated or goes back (channel: the time column)
gap        the time step exceeds ``gap_factor`` (3) times the nominal sample period (``acquisition_rate``, else
           the median step of the first samples)
nan        a sample is missing, NaN or not a number (one flag per run of such samples)
noise      the noise estimated over a block of samples exceeds ``noise_factor`` (2.5) times the sensor's
           declared ``noise``.  Estimator: the residual of each sample against the cubic through its four
           neighbours (exact for a cubic whatever the jitter of the clock), divided by its noise gain
           ``sqrt(1 + sum w^2)``, RMS over the block (``noise_window``, 0.5 s, at least 20 samples): smooth
           motion at the usual sampling rates contributes far below the sensor noise
drift      a channel declared ``steady`` (metadata ``steady: true`` or ``steady: <allowed drift>``) has the mean of
           a window (``drift_window``, 2 s) away from the mean of its first window by more than the allowed
           drift (``true``: max(10 noise, 1 % of the reference mean))
range      a value lies outside the sensor range declared in the metadata (``range: [low, high]``)
cylinder   a level channel (``measures: {branch: B}``, a ``B.level`` output, or a column position
           ``{column: C}``) is outside the cylinder: below its bottom or above its top (the engine file's
           ``cylinder_height`` and ``rest_level``; levels are measured from the rest level)
========== ====================================================================================================

:class:`AnomalyMonitor` keeps its place: ``update(t, values)`` with the whole arrays so far checks only what
is new (block rules wait for their block to be complete) and returns the new flags.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..calibration.records import Measures, RecordMeta, difference_in_unit, value_to_si

RULES = ("timestamp", "gap", "nan", "noise", "drift", "range", "cylinder")


@dataclass
class Flag:
    """One anomaly: channel, rule, the time span of the samples concerned and a message with the numbers."""

    channel: str
    rule: str
    t: float
    t_end: float
    message: str
    row: int  # index of the first sample concerned (0 = first data line of the CSV)

    def as_dict(self) -> dict[str, Any]:
        return {"channel": self.channel, "rule": self.rule, "t": self.t, "t_end": self.t_end,
                "message": self.message, "row": self.row}

    def __str__(self) -> str:
        span = f"t = {self.t:.4g} s" if self.t_end == self.t else f"t = {self.t:.4g} .. {self.t_end:.4g} s"
        return f"[{self.rule}] {self.channel} at {span}: {self.message}"


@dataclass
class ChannelLimits:
    """What the rules need to know about one channel (SI), with the unit for the messages."""

    name: str
    noise: float
    unit: str = ""
    scale: float = 1.0  # SI = scale * unit_value + shift
    shift: float = 0.0
    range: tuple[float, float] | None = None
    steady: float | None = None  # allowed drift (SI); None: not a steady quantity; nan: default rule
    cylinder: tuple[float, float] | None = None
    cylinder_what: str = ""

    def fmt(self, si: float) -> str:
        return f"{(si - self.shift) / self.scale:.4g} {self.unit}".strip()

    def fmt_diff(self, si: float) -> str:
        return f"{si / self.scale:.3g} {self.unit}".strip()


@dataclass
class RuleOptions:
    gap_factor: float = 3.0
    noise_factor: float = 2.5
    noise_window: float = 0.5  # s
    min_block: int = 20
    drift_window: float = 2.0  # s


def _cylinder_bounds(config, measures: Measures | str) -> tuple[tuple[float, float], str] | None:
    """Bounds (SI, from the rest level) of a level or column-position channel, or None."""
    if config is None or not isinstance(measures, Measures):
        return None
    branches = {b.name: b for c in config.columns for b in c.branches}
    name = measures.branch
    if name is None and measures.output and measures.output.endswith(".level"):
        name = measures.output.removesuffix(".level")
    if name is not None and name in branches:
        b = branches[name]
        return (-b.rest_level, b.cylinder_height - b.rest_level), f"branch {name!r}"
    col_name = measures.column
    if col_name is None and measures.output and measures.output.endswith(".x"):
        col_name = measures.output.removesuffix(".x")
    if col_name is not None and measures.quantity != "velocity":
        cols = {c.name: c for c in config.columns}
        if col_name in cols and len(cols[col_name].branches) == 2:
            b1, b2 = cols[col_name].branches
            r = b2.area / b1.area  # the second level moves by -x A1/A2
            lo = max(-b1.rest_level, -(b2.cylinder_height - b2.rest_level) * r)
            hi = min(b1.cylinder_height - b1.rest_level, b2.rest_level * r)
            return (lo, hi), f"column {col_name!r} (branches {b1.name!r}, {b2.name!r})"
    return None


def channel_limits(meta: RecordMeta, scales: dict[str, Any], config=None) -> dict[str, ChannelLimits]:
    """The limits of every channel from the metadata (``noise``, ``range``, ``steady``) and, with ``config``
    (the rig's :class:`~flpee_opt.config.EngineModel`), the cylinder of level channels.  ``scales`` are the
    reader's :class:`~flpee_opt.dashboard.reader.ChannelScale` objects."""
    out = {}
    for name, ch in meta.channels.items():
        sc = scales[name]
        lim = ChannelLimits(name, sc.noise_si, ch.unit, sc.scale, sc.shift)
        if ch.range is not None:
            if len(ch.range) != 2:
                raise ValueError(f"channel {name!r}: range must be [low, high] (got {ch.range!r})")
            lo, hi = (value_to_si(v, ch.unit, ch.quantity, f"channel {name!r}: range: ") for v in ch.range)
            lim.range = (min(lo, hi), max(lo, hi))
        if ch.steady is not None and ch.steady is not False:
            if ch.steady is True:
                lim.steady = math.nan
            else:
                lim.steady = abs(difference_in_unit(ch.steady, ch.unit, ch.quantity) * sc.scale)
        bounds = _cylinder_bounds(config, ch.measures)
        if bounds is not None and ch.quantity == "length":
            lim.cylinder, lim.cylinder_what = bounds
        out[name] = lim
    return out


def engine_config_for(meta: RecordMeta, yaml_path: Path):
    """The rig's engine configuration (with the record's ``set:``) for the cylinder rule, or None with the reason."""
    if not meta.engine:
        return None, "the metadata names no engine file"
    from ..config import ModelError, load_model

    path = (Path(yaml_path).parent / meta.engine).resolve()
    try:
        return load_model(path, meta.set or None), ""
    except (ModelError, OSError, ValueError) as exc:
        return None, f"engine {path}: {exc}"


def noise_residuals(t: np.ndarray, x: np.ndarray) -> np.ndarray:
    """Per sample i (2 <= i < n-2): the residual of x[i] against the cubic through samples i-2, i-1, i+1, i+2,
    divided by its noise gain, so that it has the sensor's standard deviation on pure white noise.
    NaN where the neighbourhood holds a non-finite value or times that do not increase strictly."""
    n = len(x)
    out = np.full(n, np.nan)
    if n < 5:
        return out
    i = np.arange(2, n - 2)
    nodes = [i - 2, i - 1, i + 1, i + 2]
    ti = t[i]
    tn = [t[k] for k in nodes]
    with np.errstate(all="ignore"):
        ok = np.isfinite(ti) & np.isfinite(x[i])
        for a, b in zip([i - 2, i - 1, i, i + 1], [i - 1, i, i + 1, i + 2], strict=True):
            ok &= np.isfinite(t[a]) & np.isfinite(t[b]) & (t[b] > t[a]) & np.isfinite(x[a]) & np.isfinite(x[b])
        w = []
        for j in range(4):
            wj = np.ones_like(ti)
            for k in range(4):
                if k != j:
                    wj = wj * (ti - tn[k]) / (tn[j] - tn[k])
            w.append(wj)
        pred = sum(wj * x[k] for wj, k in zip(w, nodes, strict=True))
        gain = np.sqrt(1.0 + sum(wj**2 for wj in w))
        r = (x[i] - pred) / gain
    out[i] = np.where(ok, r, np.nan)
    return out


@dataclass
class _Run:
    """An open run of flagged samples (nan, range, cylinder, noise, drift): extended while it lasts."""

    flag: Flag
    last: int


@dataclass
class AnomalyMonitor:
    limits: dict[str, ChannelLimits]
    time_column: str = "time_s"
    nominal_period: float | None = None
    options: RuleOptions = field(default_factory=RuleOptions)
    flags: list[Flag] = field(default_factory=list)
    _done: int = 0  # samples checked by the per-sample rules
    _blocks: dict[str, int] = field(default_factory=dict)  # next noise block per channel
    _drift_next: dict[str, int] = field(default_factory=dict)
    _drift_ref: dict[str, float] = field(default_factory=dict)
    _open: dict[tuple[str, str], _Run] = field(default_factory=dict)
    _t_max: float = -math.inf

    # ---- helpers ---------------------------------------------------------------------------------------
    def _emit(self, channel: str, rule: str, k: int, t: np.ndarray, message: str, k_end: int | None = None,
              extend: bool = False) -> Flag | None:
        """A flag for sample k (to k_end); with ``extend`` a flag of the same rule and channel whose last sample
        is k - 1 (or whose block ends right before) is extended instead."""
        k_end = k if k_end is None else k_end
        t0, t1 = float(t[k]), float(t[k_end])
        key = (channel, rule)
        run = self._open.get(key)
        if extend and run is not None and run.last >= k - 1:
            run.flag.t_end = max(run.flag.t_end, t1) if math.isfinite(t1) else run.flag.t_end
            run.last = k_end
            return None
        flag = Flag(channel, rule, t0, t1, message, int(k))
        self.flags.append(flag)
        self._open[key] = _Run(flag, k_end)
        return flag

    def _period(self, t: np.ndarray) -> float | None:
        if self.nominal_period:
            return self.nominal_period
        good = t[np.isfinite(t)][:50]
        d = np.diff(good)
        d = d[d > 0]
        if len(d) >= 5:
            self.nominal_period = float(np.median(d))
        return self.nominal_period

    # ---- the rules ---------------------------------------------------------------------------------------
    def update(self, t: np.ndarray, values: dict[str, np.ndarray]) -> list[Flag]:
        """Check the samples not yet checked (``t`` and ``values``: everything read so far, SI)."""
        before = len(self.flags)
        n = len(t)
        start = self._done
        if n < start:  # the file was rewritten: start again
            self.reset()
            start = 0
        if n > start:
            self._time_rules(t, start, n)
            for name, x in values.items():
                lim = self.limits.get(name)
                if lim is None:
                    continue
                self._sample_rules(name, lim, t, x, start, n)
            self._done = n
        for name, x in values.items():
            lim = self.limits.get(name)
            if lim is None:
                continue
            self._noise_rule(name, lim, t, x)
            if lim.steady is not None:
                self._drift_rule(name, lim, t, x)
        return self.flags[before:]

    def reset(self) -> None:
        self.flags.clear()
        self._done = 0
        self._blocks.clear()
        self._drift_next.clear()
        self._drift_ref.clear()
        self._open.clear()
        self._t_max = -math.inf

    def _time_rules(self, t: np.ndarray, start: int, n: int) -> None:
        ch = self.time_column
        period = self._period(t)
        for k in range(start, n):
            tk = t[k]
            if not math.isfinite(tk):
                self._emit(ch, "nan", k, t, f"missing or non-numeric time at row {k + 2}", extend=True)
                continue
            if math.isfinite(self._t_max):
                if tk <= self._t_max:
                    kind = "repeated" if tk == self._t_max else "decreasing"
                    self._emit(ch, "timestamp", k, t, f"{kind} timestamp at row {k + 2}: t = {tk:.6g} s after "
                               f"{self._t_max:.6g} s")
                elif period and tk - self._t_max > self.options.gap_factor * period:
                    gap = tk - self._t_max
                    self._emit(ch, "gap", k, t, f"no sample for {gap:.4g} s before row {k + 2} (nominal period "
                               f"{period:.4g} s, {gap / period:.0f} periods)")
            self._t_max = max(self._t_max, tk)

    def _sample_rules(self, name: str, lim: ChannelLimits, t: np.ndarray, x: np.ndarray, start: int, n: int) -> None:
        seg = x[start:n]
        bad = ~np.isfinite(seg)
        for k in np.flatnonzero(bad) + start:
            self._emit(name, "nan", int(k), t, f"missing or NaN sample at row {k + 2}", extend=True)
        with np.errstate(invalid="ignore"):
            if lim.range is not None:
                lo, hi = lim.range
                out = (seg < lo) | (seg > hi)
                for k in np.flatnonzero(out) + start:
                    self._emit(name, "range", int(k), t, f"{lim.fmt(x[k])} outside the sensor range "
                               f"[{lim.fmt(lo)}, {lim.fmt(hi)}] at row {k + 2}", extend=True)
            if lim.cylinder is not None:
                lo, hi = lim.cylinder
                out = (seg < lo) | (seg > hi)
                for k in np.flatnonzero(out) + start:
                    where = "below the bottom" if x[k] < lo else "above the top"
                    self._emit(name, "cylinder", int(k), t, f"level {lim.fmt(x[k])} {where} of the cylinder of "
                               f"{lim.cylinder_what} (allowed {lim.fmt(lo)} .. {lim.fmt(hi)} from the rest level)",
                               extend=True)

    def _block_size(self, seconds: float, t: np.ndarray) -> int | None:
        period = self._period(t)
        if not period:
            return None
        return max(self.options.min_block, round(seconds / period))

    def _noise_rule(self, name: str, lim: ChannelLimits, t: np.ndarray, x: np.ndarray) -> None:
        size = self._block_size(self.options.noise_window, t)
        if size is None:
            return
        b = self._blocks.get(name, 0)
        n = len(x)
        while (b + 1) * size + 2 <= n:
            lo, hi = b * size, (b + 1) * size
            r = noise_residuals(t[max(lo - 2, 0):hi + 2], x[max(lo - 2, 0):hi + 2])
            r = r[np.isfinite(r)]
            if len(r) >= max(5, size // 4):
                sigma = float(np.sqrt(np.mean(r**2)))
                if sigma > self.options.noise_factor * lim.noise:
                    self._emit(name, "noise", lo, t, f"noise {lim.fmt_diff(sigma)} RMS, {sigma / lim.noise:.1f} times "
                               f"the declared {lim.fmt_diff(lim.noise)} (from row {lo + 2})", k_end=hi - 1,
                               extend=True)
            b += 1
        self._blocks[name] = b

    def _drift_rule(self, name: str, lim: ChannelLimits, t: np.ndarray, x: np.ndarray) -> None:
        size = self._block_size(self.options.drift_window, t)
        if size is None:
            return
        n = len(x)
        b = self._drift_next.get(name, 0)
        while (b + 1) * size <= n:
            lo, hi = b * size, (b + 1) * size
            seg = x[lo:hi]
            seg = seg[np.isfinite(seg)]
            if len(seg) >= size // 2:
                mean = float(np.mean(seg))
                if name not in self._drift_ref:
                    self._drift_ref[name] = mean
                else:
                    ref = self._drift_ref[name]
                    tol = lim.steady
                    if tol is None or math.isnan(tol):
                        tol = max(10.0 * lim.noise, 0.01 * abs(ref))
                    if abs(mean - ref) > tol:
                        self._emit(name, "drift", lo, t, f"mean {lim.fmt(mean)} over this window vs {lim.fmt(ref)} "
                                   f"in the first {self.options.drift_window:g} s: drift {lim.fmt_diff(mean - ref)} "
                                   f"(allowed {lim.fmt_diff(tol)})", k_end=hi - 1, extend=True)
            b += 1
        self._drift_next[name] = b
