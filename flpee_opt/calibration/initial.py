"""Initial guess of the shooting NLP.

Node states from the event-driven simulation at the initial guesses; the states that a channel measures directly
(a level or position, and its derivative the velocity: channels linear in one state) are taken from the smoothed
data (Savitzky-Golay), the other states are moved towards the remaining channels (a few regularised Gauss-Newton
steps per node).  Where a measured level is at rest for at least 2 s (|dy/dt| below the noise of the smoothed
derivative), the column is frozen in the first stage's stuck schedule.
"""

from __future__ import annotations

import math

import casadi as ca
import numpy as np

from .exact import ExactModel, shrink
from .layout import DecisionLayout
from .problem import Problem, RecordData
from .shooting import ShootingNLP, smoothed_parameters

STILL_MIN_DURATION = 2.0  # s: a measured rest at least this long freezes the column in the first stage
PRIOR_MEASURED, PRIOR_OTHER = 1e-4, 5e-2  # scaled prior widths in the output inversion


def guess_simulations(problem: Problem, exact: ExactModel) -> list[tuple[np.ndarray, np.ndarray]]:
    """Event-driven simulation of every record at the initial guesses: (times on the record clock, scaled
    states); a failed simulation gives the initial state alone."""
    from ..simulate import SimulationError

    out = []
    for r, rd in enumerate(problem.records):
        p = problem.guess_p(r)
        x0 = np.asarray(problem.engine.initial_state(p)).ravel()
        t_rel_end = float(rd.grid[-1] - rd.grid[0])
        try:
            res = exact.simulator(p).run(t_end=max(t_rel_end, 1e-3), x0=x0, output_step=min(
                5e-3, float(np.median(np.diff(rd.grid)))))
            out.append((res.t + rd.grid[0], res.x))
        except SimulationError:
            out.append((np.array([rd.grid[0]]), x0[None, :]))
    return out


class Initialiser:
    """The initial unknowns ``w0`` and, per record, the stuck schedule seen in the data."""

    def __init__(self, problem: Problem, layout: DecisionLayout, nlp: ShootingNLP,
                 guesses: list[tuple[np.ndarray, np.ndarray]]) -> None:
        self.problem, self.layout, self.nlp, self.guesses = problem, layout, nlp, guesses

    def initial_guess(self) -> tuple[np.ndarray, list[np.ndarray]]:
        pb, lay = self.problem, self.layout
        w0 = np.zeros(lay.n_w)
        w0[: lay.nq] = lay.q_init
        schedules = []
        for r, rd in enumerate(pb.records):
            nodes, x0_data, sched = self._record_guess(r, rd)
            s0, s1 = lay.node_slices[r]
            w0[s0:s1] = nodes.ravel()
            for (rr, s), k in lay.x0_k.items():
                if rr == r:
                    w0[k] = x0_data[s]
            schedules.append(sched)
        return lay.clip(w0), schedules

    def _record_guess(self, r: int, rd: RecordData) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Node states (N, nx), the initial state, the stuck schedule (nc x steps) of record ``r``."""
        from scipy.signal import savgol_filter

        pb = self.problem
        sched = np.zeros((pb.nc, rd.n_nodes * pb.M))
        mid = rd.step_midpoints()
        p = pb.guess_p(r)
        x0 = np.asarray(pb.engine.initial_state(p)).ravel()
        node_t = rd.node_times(pb.M)
        ts, xs = self.guesses[r]
        nodes = np.column_stack([np.interp(node_t, ts, xs[:, j]) for j in range(pb.nx)])  # (N, nx)
        x0_data = x0.copy()
        fixed: set[int] = set()
        linear_channels: set[int] = set()
        for ci, rc, gidx, y, sigma in rd.channels:
            lin = self._linear_state(rc, p, rd.valve_open)
            if lin is None or rc.gauge:
                continue
            (i, alpha, beta), deriv = lin
            y = y - pb.channel_fit[pb.channel_list[ci]].fixed_offset
            tk = rd.grid[gidx]
            if len(tk) < 15:
                continue
            dt = float(np.median(np.diff(tk)))
            win = max(7, round(0.15 / dt) | 1)
            win = min(win, (len(tk) // 2) * 2 - 1)
            ys = savgol_filter(y, win, 3)
            nodes[:, i] = (np.interp(node_t, tk, ys) - beta) / alpha
            x0_data[i] = (np.interp(rd.grid[0], tk, ys) - beta) / alpha
            fixed.add(i)
            linear_channels.add(ci)
            if deriv is None:
                continue
            j, gamma, delta = deriv
            yd = savgol_filter(y, win, 3, deriv=1, delta=dt)
            nodes[:, j] = (np.interp(node_t, tk, yd) - delta) / gamma
            x0_data[j] = (np.interp(rd.grid[0], tk, yd) - delta) / gamma
            fixed.add(j)
            vname = pb.state_names[j]
            if vname.endswith(".v") and vname[:-2] in pb.column_names:
                self._still_in_data(sched[pb.column_names.index(vname[:-2])], mid, tk, yd, sigma, win, dt)
        others = [ch for ch in rd.channels if ch[0] not in linear_channels]
        if others:
            nodes = self._invert_outputs(rd, p, nodes, node_t, others, fixed)
        return nodes, x0_data, sched

    @staticmethod
    def _still_in_data(sched_c: np.ndarray, mid: np.ndarray, tk: np.ndarray, yd: np.ndarray, sigma: float,
                       win: int, dt: float) -> None:
        """Freeze the column (``sched_c`` = 1) where the measured level is at rest (|dy/dt| below the noise
        level of the smoothed derivative) for at least ``STILL_MIN_DURATION``, shrunk by the stick margin."""
        from scipy.signal import savgol_coeffs

        sd = sigma * float(np.linalg.norm(savgol_coeffs(win, 3, deriv=1, delta=dt)))
        still = np.abs(yd) < 1.0 * sd
        k = 0
        while k < len(still):
            if not still[k]:
                k += 1
                continue
            e = k
            while e + 1 < len(still) and still[e + 1]:
                e += 1
            if tk[e] - tk[k] >= STILL_MIN_DURATION:
                a, b = shrink(tk[k], tk[e] if e < len(still) - 1 else math.inf)
                sched_c[(mid >= a) & (mid <= b)] = 1.0
            k = e + 1

    def _invert_outputs(self, rd: RecordData, p: np.ndarray, nodes: np.ndarray, node_t: np.ndarray,
                        channels: list, fixed: set[int]) -> np.ndarray:
        """Move the node states towards the measurements of the channels that are not a single state (e.g. a
        chamber pressure): a few Gauss-Newton steps on sum ((y - h(x)) / sigma)^2 + sum ((x - x_guess) / s)^2,
        with a tight prior (s = 1e-4) on states already taken from the data and a loose one (s = 0.05) on the
        others (scaled states)."""
        pb, nlp = self.problem, self.nlp
        rows = [nlp.row_h[pb.channel_list[ch[0]]] for ch in channels]
        sig = np.array([ch[4] for ch in channels])
        p_amb = p[pb.engine.param_index("ambient.pressure")]
        meas = []
        for ci, rc, gidx, y, sigma in channels:
            yy = y - pb.channel_fit[pb.channel_list[ci]].fixed_offset + (p_amb if rc.gauge else 0.0)
            meas.append(np.interp(node_t, rd.grid[gidx], yy))
        meas = np.array(meas).T  # (N, nch)
        prior = np.array([PRIOR_MEASURED if i in fixed else PRIOR_OTHER for i in range(pb.nx)])
        out = nodes.copy()
        for j in range(len(out)):
            xg = out[j].copy()
            xj = xg.copy()
            for _ in range(4):
                yv, jv = nlp.hjac(xj, p, 1e-3, rd.valve_open, np.zeros(pb.nc))
                yv = np.asarray(yv).ravel()[rows]
                jv = np.asarray(jv)[rows]
                if not (np.all(np.isfinite(yv)) and np.all(np.isfinite(jv))):
                    break
                a = jv / sig[:, None]
                lhs = a.T @ a + np.diag(1.0 / prior ** 2)
                rhs = a.T @ ((meas[j] - yv) / sig) - (xj - xg) / prior ** 2
                step = np.linalg.solve(lhs, rhs)
                xj = xj + step
                if np.max(np.abs(step)) < 1e-10:
                    break
            if np.all(np.isfinite(xj)):
                out[j] = xj
        return out

    def _linear_state(self, rc, p: np.ndarray, vo: np.ndarray):
        """If channel output = alpha * x_i + beta and its time derivative = gamma * x_j + delta (scaled states),
        return ((i, alpha, beta), (j, gamma, delta) or None); else None."""
        pb = self.problem
        eng = pb.engine
        x = ca.SX.sym("x", pb.nx)
        pe = smoothed_parameters(eng, p, pb.options.velocity_width)
        u = eng.smooth_modes(x, ca.DM(pe), ca.DM(vo) if len(vo) else ca.DM(0, 1))
        h = eng.outputs(x, u, pe)[rc.index]
        jh = ca.jacobian(h, x)
        if ca.depends_on(jh, x):
            return None
        jv = np.asarray(ca.evalf(ca.densify(jh))).ravel()
        nz = np.where(np.abs(jv) > 1e-14)[0]
        if len(nz) != 1:
            return None
        i = int(nz[0])
        beta = float(ca.evalf(ca.substitute(h, x, ca.DM.zeros(pb.nx))))
        h1 = ca.mtimes(jh, eng.rhs(x, u, pe))
        j1 = ca.jacobian(h1, x)
        deriv = None
        if not ca.depends_on(j1, x):
            jv1 = np.asarray(ca.evalf(ca.densify(j1))).ravel()
            nz1 = np.where(np.abs(jv1) > 1e-14)[0]
            if len(nz1) == 1:
                delta = float(ca.evalf(ca.substitute(h1, x, ca.DM.zeros(pb.nx))))
                deriv = (int(nz1[0]), float(jv1[nz1[0]]), delta)
        return (i, float(jv[i]), beta), deriv
