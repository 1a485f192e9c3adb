"""Follow a folder of records while an acquisition writes them, without locking or modifying any file.

A record is ``RUN.csv`` (a growing CSV: a header line, then one line per sample) plus its sidecar
``RUN.yaml`` (the metadata of :mod:`flpee_opt.calibration.records`).  :class:`LiveRecord` reads the CSV
incrementally: each :meth:`LiveRecord.poll` opens the file read-only, reads the bytes appended since the
last poll and closes it again.  Only complete lines (ending in a newline) are taken; a line the writer
has half written is left for the next poll.  A file that shrinks (rewritten by the acquisition) is read
again from the start.  Nothing is locked (plain ``open(path, "rb")``, no ``fcntl``), nothing is written.

Unlike :func:`flpee_opt.calibration.records.load_record`, which rejects a record with NaNs or a clock going
back, the live reader keeps every sample as it is (non-numeric entries become NaN): the anomaly rules
(:mod:`flpee_opt.dashboard.anomalies`) flag them instead.  Units and calibration are those of the
metadata, converted with the records module's own functions (``physical = gain * reading + offset``,
then SI).
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..calibration.records import (
    ChannelMeta,
    RecordError,
    RecordMeta,
    difference_in_unit,
    load_metadata,
    unit_factor,
)


@dataclass
class ChannelScale:
    """How to turn the CSV numbers of one channel into SI values (and back, for display in its unit)."""

    name: str
    column: str
    meta: ChannelMeta
    gain: float
    offset: float  # calibration offset, channel unit
    scale: float  # SI = scale * physical + shift
    shift: float
    noise_si: float

    @classmethod
    def from_meta(cls, name: str, meta: ChannelMeta) -> ChannelScale:
        where = f"channel {name!r}: "
        scale, shift = unit_factor(meta.unit, meta.quantity, where)
        offset = difference_in_unit(meta.calibration.offset, meta.unit, meta.quantity)
        noise = difference_in_unit(meta.noise, meta.unit, meta.quantity) * scale
        return cls(name, meta.column or name, meta, float(meta.calibration.gain), offset, scale, shift, float(noise))

    def to_si(self, reading: np.ndarray) -> np.ndarray:
        return self.scale * (self.gain * np.asarray(reading, dtype=float) + self.offset) + self.shift

    def to_unit(self, si: np.ndarray) -> np.ndarray:
        """SI back to the channel unit (calibrated physical value, as the bench shows it)."""
        return (np.asarray(si, dtype=float) - self.shift) / self.scale


def _parse_field(text: str) -> float:
    try:
        return float(text)
    except ValueError:
        return math.nan


@dataclass
class LiveRecord:
    """One run of a folder: its CSV read incrementally, its metadata re-read when the YAML changes."""

    csv_path: Path
    meta: RecordMeta | None = None
    meta_error: str = ""
    header: list[str] = field(default_factory=list)
    channels: dict[str, ChannelScale] = field(default_factory=dict)
    _offset: int = 0
    _meta_mtime: float | None = None
    _t: list[np.ndarray] = field(default_factory=list)
    _cols: list[np.ndarray] = field(default_factory=list)
    _cache: np.ndarray | None = None
    n_bad_lines: int = 0
    resets: int = 0

    @property
    def yaml_path(self) -> Path:
        return self.csv_path.with_suffix(".yaml")

    @property
    def name(self) -> str:
        if self.meta is not None and self.meta.record:
            return self.meta.record
        return self.csv_path.stem

    @property
    def time_column(self) -> str:
        return self.meta.time_column if self.meta is not None else "time_s"

    # ---- metadata ------------------------------------------------------------------------------------
    def _reload_meta(self) -> bool:
        try:
            mtime = os.stat(self.yaml_path).st_mtime_ns
        except OSError:
            if self.meta_error == "":
                self.meta_error = f"no metadata {self.yaml_path.name} beside {self.csv_path.name}"
            return False
        if mtime == self._meta_mtime:
            return False
        self._meta_mtime = mtime
        try:
            meta = load_metadata(self.yaml_path)
            channels = {k: ChannelScale.from_meta(k, m) for k, m in meta.channels.items()}
        except RecordError as exc:
            self.meta, self.channels, self.meta_error = None, {}, str(exc)
            return True
        self.meta, self.channels, self.meta_error = meta, channels, ""
        return True

    # ---- data ----------------------------------------------------------------------------------------
    def poll(self) -> int:
        """Read what was appended since the last poll; returns the number of new samples (-1: reset)."""
        self._reload_meta()
        try:
            size = os.stat(self.csv_path).st_size
        except OSError:
            return 0
        reset = False
        if size < self._offset:  # rewritten: start again
            self._offset, self.header, self._t, self._cols, self._cache = 0, [], [], [], None
            self.resets += 1
            reset = True
        if size == self._offset:
            return -1 if reset else 0
        with open(self.csv_path, "rb") as fh:  # read-only, no lock
            fh.seek(self._offset)
            chunk = fh.read(size - self._offset)
        end = chunk.rfind(b"\n")
        if end < 0:
            return -1 if reset else 0
        self._offset += end + 1
        lines = chunk[: end + 1].decode("utf-8", errors="replace").splitlines()
        rows = []
        for line in lines:
            line = line.strip()
            if not line or line.startswith("#"):
                continue
            parts = [p.strip() for p in line.split(",")]
            if not self.header:
                self.header = parts
                continue
            if len(parts) != len(self.header):
                self.n_bad_lines += 1
                parts = (parts + [""] * len(self.header))[: len(self.header)]
            rows.append([_parse_field(p) for p in parts])
        if not rows:
            return -1 if reset else 0
        block = np.array(rows, dtype=float)
        self._cols.append(block)
        self._cache = None
        return -1 if reset else len(rows)

    def table(self) -> np.ndarray:
        """All samples read so far, one row per CSV line, columns as in :attr:`header`."""
        if self._cache is None:
            self._cache = np.concatenate(self._cols) if self._cols else np.zeros((0, len(self.header)))
        return self._cache

    def __len__(self) -> int:
        return len(self.table())

    def time(self) -> np.ndarray:
        """The time column (s) as written, NaN where unreadable."""
        tab = self.table()
        col = self.time_column
        if col not in self.header:
            return np.zeros(0)
        return tab[:, self.header.index(col)]

    def reading(self, channel: str) -> np.ndarray:
        """The CSV numbers of one channel (channel unit, before calibration), NaN where missing."""
        tab = self.table()
        col = self.channels[channel].column
        if col not in self.header:
            return np.full(len(tab), np.nan)
        return tab[:, self.header.index(col)]

    def values_si(self) -> dict[str, np.ndarray]:
        """Every declared channel, calibrated and in SI."""
        return {k: ch.to_si(self.reading(k)) for k, ch in self.channels.items()}

    def missing_columns(self) -> list[str]:
        if not self.header:
            return []
        return [k for k, ch in self.channels.items() if ch.column not in self.header]


def find_runs(folder: Path) -> list[Path]:
    """The CSV files of a records folder (each a run), by name."""
    return sorted(p for p in Path(folder).glob("*.csv") if p.is_file())
