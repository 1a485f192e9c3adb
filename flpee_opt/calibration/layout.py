"""The decision vector of the shooting NLP: ``W = [q; nodes]``.

``q`` (scaled by ``q_scale``): shared parameters, per-record parameters, sensor offsets, float gains, free
initial states, in this order; then, per record, the scaled states at its shooting nodes (nx per node, node
by node).  The residual vector follows the records and, within a record, its channels.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from .problem import Problem

KINDS = ("shared", "per_record", "offset", "float", "x0")
FLOAT_SCALE = 1e-3  # s^2: scale of the float gains
OFFSET_SCALE = 10.0  # sensor offsets are scaled by 10 x the channel's noise
POSITIVE_NODE_BOUND = 1e-3  # scaled lower bound of masses and temperatures at the nodes


@dataclass(frozen=True)
class Entry:
    """One estimated quantity: ``kind`` (one of :data:`KINDS`), its name in the results, the record it
    belongs to (None for shared parameters and float gains), and the parameter path, channel or state index."""

    kind: str
    name: str
    scale: float
    lower: float  # SI bounds; the scaled ones are lower / scale
    upper: float
    initial: float  # SI; NaN for free initial states (set at initialisation)
    record: int | None = None
    path: str | None = None
    channel: str | None = None
    state: int | None = None


class DecisionLayout:
    """Where every unknown and residual of the problem lives in the NLP's vectors, and their bounds."""

    def __init__(self, problem: Problem) -> None:
        self.problem = pb = problem
        entries: list[Entry] = []
        for fp in pb.parameters:
            if not fp.per_record:
                entries.append(Entry("shared", fp.path, fp.scale, fp.lower, fp.upper, fp.initial, path=fp.path))
        for r, rd in enumerate(pb.records):
            for fp in pb.parameters:
                if fp.per_record:
                    entries.append(Entry("per_record", f"{fp.path}@{rd.name}", fp.scale, fp.lower, fp.upper,
                                         pb.per_record_initial[(r, fp.path)], record=r, path=fp.path))
        for r, rd in enumerate(pb.records):
            for ci, *_ in rd.channels:
                name = pb.channel_list[ci]
                if pb.channel_fit[name].offset == "estimate":
                    entries.append(Entry("offset", f"offset.{rd.name}.{name}", rd.record.noise[name] * OFFSET_SCALE,
                                         -math.inf, math.inf, 0.0, record=r, channel=name))
        for name in pb.float_channels:
            if pb.channel_fit[name].float_sink == "estimate":
                entries.append(Entry("float", f"float_sink.{name}", FLOAT_SCALE, -math.inf, math.inf, 0.0,
                                     channel=name))
        for r, rd in enumerate(pb.records):
            for s in rd.free_states:
                entries.append(Entry("x0", f"initial.{rd.name}.{pb.state_names[s]}", 1.0,
                                     0.0 if pb.positive_state(s) else -math.inf, math.inf, math.nan, record=r, state=s))
        self.entries = entries
        self.names = [e.name for e in entries]
        self.nq = nq = len(entries)
        self.q_scale = np.array([e.scale for e in entries])
        self.q_init = np.array([e.initial / e.scale for e in entries])
        self.dynamic = np.array([k for k, e in enumerate(entries) if e.kind in ("shared", "per_record", "x0")], dtype=int)
        self.shared_k = {e.path: k for k, e in enumerate(entries) if e.kind == "shared"}
        self.per_k = {(e.record, e.path): k for k, e in enumerate(entries) if e.kind == "per_record"}
        self.off_k = {(e.record, e.channel): k for k, e in enumerate(entries) if e.kind == "offset"}
        self.float_k = {e.channel: k for k, e in enumerate(entries) if e.kind == "float"}
        self.x0_k = {(e.record, e.state): k for k, e in enumerate(entries) if e.kind == "x0"}
        # node states, record after record
        nx = pb.nx
        self.node_slices: list[tuple[int, int]] = []
        pos = nq
        for rd in pb.records:
            self.node_slices.append((pos, pos + nx * rd.n_nodes))
            pos += nx * rd.n_nodes
        self.n_w = pos
        # residuals, record after record
        self.res_slices: list[tuple[int, int]] = []
        pos = 0
        for rd in pb.records:
            n = sum(len(ch[3]) for ch in rd.channels)
            self.res_slices.append((pos, pos + n))
            pos += n
        self.n_res = pos
        # bounds of W (scaled)
        lb, ub = np.full(self.n_w, -np.inf), np.full(self.n_w, np.inf)
        lb[:nq] = [e.lower / e.scale for e in entries]
        ub[:nq] = [e.upper / e.scale for e in entries]
        for s0, s1 in self.node_slices:
            for s in range(nx):
                if pb.positive_state(s):
                    lb[s0 + s: s1: nx] = POSITIVE_NODE_BOUND
        self.lbw, self.ubw = lb, ub

    def records_of(self, k: int) -> list[int] | None:
        """The records that unknown ``k`` affects (None: all)."""
        return [self.entries[k].record] if self.entries[k].kind in ("per_record", "offset", "x0") else None

    def nodes(self, w: np.ndarray, r: int) -> np.ndarray:
        """The node states of record ``r`` in ``w``, shape (n_nodes, nx)."""
        s0, s1 = self.node_slices[r]
        return w[s0:s1].reshape(-1, self.problem.nx)

    def estimates(self, w: np.ndarray) -> np.ndarray:
        """The estimated quantities in SI (``q * q_scale``)."""
        return w[: self.nq] * self.q_scale

    def clip(self, w: np.ndarray) -> np.ndarray:
        return np.clip(w, self.lbw, self.ubw)

    def of_kind(self, *kinds: str) -> list[int]:
        return [k for k, e in enumerate(self.entries) if e.kind in kinds]

    def describe(self) -> dict[str, Any]:
        return {"n_unknowns": self.n_w, "n_estimated": self.nq, "n_residuals": self.n_res}
