"""Crossing location: which root function of ``Engine.roots`` changed sign in a chunk, and when exactly.

Detection.  The root functions are evaluated at every output point of a chunk; a root crosses when its
value there has the strict opposite of its last sign (a root resting exactly on zero has not crossed).
Only the roots that matter in the current modes are watched (a stuck column's velocity root is not, its
break-loose root is), a physical limit only when it goes negative, and a root that has just fired is
disarmed until it has moved ``REARM`` away from zero, so that a root lying on zero right after its event
(value ~1e-12) cannot chatter (Zeno) at the same instant.  Two crossings of one root within one output
step are not seen: keep ``output_step`` well below the shortest valve window.

Location.  Within the output step [0, tau] where a crossing was seen, each crossed root in turn is
located by a safeguarded Newton iteration on exact integrations from the step's start (never on an
interpolant): the first iterate is the root of the cubic Hermite interpolant of g on the current
bracket (the values of g and of dg/dt = grad(g) . f, from CasADi, at both ends; the secant root if the
cubic has none inside), moved tol/2 later; each iterate is integrated to, shrinks the bracket [lo, hi]
(lo before the crossing, hi past it), and is followed by a Newton step aimed tol/2 past the crossing,
replaced by bisection when it would leave the bracket.  The iteration stops when the bracket is at most
2 tol wide or the Newton step from a post-crossing iterate is at most tol, so the state returned always
lies just past the crossing (the root has its new sign), within tol = ``event_tolerance`` x max(1, t) of
it.  Aiming tol/2 past the estimate makes an accurate estimate the last iterate: 2.0 integrations per
event on the U-engine's warm-up (2.4 when the estimates aimed at the root itself).  A later root is only searched for before the earliest crossing
found so far; every root with its new sign at the returned state has fired.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import casadi as ca
import numpy as np

from ..model import Engine
from .buffered import BufferedFunction
from .stepping import Stepper

REARM = 1e-9  # a root that has fired is watched again once |g| exceeds this


@dataclass
class Crossing:
    """The earliest crossing of a chunk: its time and (integrated) state, the roots that fired, and the
    signs of all roots just before it."""

    time: float
    y: np.ndarray
    fired: list[int]
    sign_before: np.ndarray


class CrossingLocator:
    """The root functions of one engine, their time derivatives along the flow, and the location of a
    crossing on exact integrations (module docstring).  ``event_tolerance`` (s, times max(1, t))."""

    def __init__(self, engine: Engine, stepper: Stepper, event_tolerance: float) -> None:
        self.event_tolerance = event_tolerance
        self._stepper = stepper
        self._nx = stepper.nx
        self._g = BufferedFunction(engine.roots)
        g_expr = engine.roots(engine.x, engine.u, engine.p)
        rhs_expr = engine.rhs(engine.x, engine.u, engine.p)
        self._gdot_fn = BufferedFunction(ca.Function("roots_dot", [engine.x, engine.u, engine.p],
                                                     [ca.jtimes(g_expr, engine.x, rhs_expr)]))
        self.root_info = engine.root_info
        self._layout = engine.layout
        self.is_limit = np.array([info.kind == "limit" for info in self.root_info], dtype=bool)

    def roots(self, y: np.ndarray, u: np.ndarray, p: np.ndarray) -> np.ndarray:
        """The root functions at the augmented state ``y``."""
        return self._g(y[: self._nx], u, p)

    def gdot(self, y: np.ndarray, u: np.ndarray, p: np.ndarray) -> np.ndarray:
        """Time derivatives of the root functions along the flow (1/s)."""
        return self._gdot_fn(y[: self._nx], u, p)

    def relevant(self, u: np.ndarray) -> np.ndarray:
        """The roots watched with modes ``u``: a column's velocity root while it moves, its break-loose
        root while it is stuck, every other root always."""
        mask = np.ones(len(self.root_info), dtype=bool)
        for i, info in enumerate(self.root_info):
            if info.kind == "velocity":
                mask[i] = u[self._layout.stuck_of(info.column)] < 0.5
            elif info.kind == "unstick":
                mask[i] = u[self._layout.stuck_of(info.column)] > 0.5
        return mask

    def post_signs(self, g: np.ndarray, fired: list[int], sign_before: np.ndarray, u: np.ndarray) -> np.ndarray:
        """Signs of the root functions after an event: a root that just fired has the sign opposite to
        the one it had before (its value is ~0 and unreliable); a velocity root of a column that just broke
        loose takes the direction of its motion."""
        signs = np.sign(g)
        for i in fired:
            signs[i] = -sign_before[i] if sign_before[i] != 0 else 1.0
        for i, info in enumerate(self.root_info):
            if info.kind == "velocity" and (signs[i] == 0 or (u[self._layout.stuck_of(info.column)] > 0.5)):
                signs[i] = u[self._layout.direction_of(info.column)] or 1.0
            elif signs[i] == 0:
                signs[i] = 1.0
        return signs

    def locate(self, y0: np.ndarray, u: np.ndarray, tau: float, t0: float, crossed: np.ndarray,
               g_sign: np.ndarray, y_end: np.ndarray | None, p: np.ndarray) -> tuple[float, np.ndarray, list[int]]:
        """Earliest crossing among ``crossed`` within (0, tau] after state ``y0`` at ``t0`` (module
        docstring); ``y_end``: the state at ``tau`` if known.  Returns (time offset, state, indices of the
        roots that fired)."""
        advance = self._stepper.advance
        tol = self.event_tolerance * max(1.0, abs(t0))
        g0 = self.roots(y0, u, p)
        d0 = self.gdot(y0, u, p)
        best_tau, best_y = tau, y_end
        for i in crossed:
            pre = g_sign[i]
            lo, hi = 0.0, best_tau
            y_hi = advance(y0, u, hi, t0, p) if best_y is None else best_y
            g_hi = self.roots(y_hi, u, p)[i]
            if g_hi * pre >= 0:
                continue  # crosses later than the earliest one found so far
            d_hi = self.gdot(y_hi, u, p)[i]
            x = hermite_root(g0[i], d0[i] * hi, g_hi, d_hi * hi) * hi
            if not lo < x < hi:
                x = hi * g0[i] / (g0[i] - g_hi) if g0[i] != g_hi else 0.5 * hi
            if x + 0.5 * tol < hi:
                x += 0.5 * tol  # aim just past the crossing: an accurate estimate then needs one integration
            for _ in range(40):
                y_x = advance(y0, u, x, t0, p)
                g_x = self.roots(y_x, u, p)[i]
                on_pre = g_x * pre >= 0
                if on_pre:
                    lo = x
                else:
                    hi, y_hi = x, y_x
                if hi - lo <= 2 * tol:
                    break
                d_x = self.gdot(y_x, u, p)[i]
                root = x - g_x / d_x if d_x != 0 else 0.5 * (lo + hi)
                if not on_pre and x - root <= tol:
                    break  # x is past the crossing, within tol of it
                nxt = root + 0.5 * tol  # aim just past the crossing: the next iterate is then accepted
                if not lo < nxt < hi:
                    nxt = 0.5 * (lo + hi)
                x = nxt
            best_tau, best_y = hi, y_hi
        if best_y is None:
            best_y = advance(y0, u, best_tau, t0, p)
        g_final = self.roots(best_y, u, p)
        fired = [int(i) for i in crossed if g_final[i] * g_sign[i] < 0]
        return best_tau, best_y, fired


class RootSigns:
    """The crossing test of one run: the last sign of every root and which roots are armed."""

    def __init__(self, locator: CrossingLocator, y: np.ndarray, u: np.ndarray, p: np.ndarray) -> None:
        self._locator, self._p = locator, p
        self.sign = locator.post_signs(locator.roots(y, u, p), [], np.zeros(0), u)
        self.armed = np.ones(len(locator.root_info), dtype=bool)

    def scan(self, ys: np.ndarray, gs: np.ndarray, y: np.ndarray, u: np.ndarray, t: float, tau: float,
             grid: np.ndarray) -> tuple[int, Crossing | None]:
        """The first output point of a chunk (from ``y`` at ``t``, states ``ys`` and roots ``gs`` at
        t + tau * grid) where a watched root crossed, and that crossing located; (len(grid), None) if
        there is none.  The signs are updated over the points before it."""
        loc = self._locator
        mask = loc.relevant(u)
        armed, is_limit = self.armed, loc.is_limit
        for k in range(len(grid)):
            armed |= np.abs(gs[k]) > REARM
            crossed = np.where(mask & armed & (gs[k] * self.sign < 0) & ~(is_limit & (self.sign < 0)))[0]
            if crossed.size:
                t_k0 = t + tau * (grid[k - 1] if k > 0 else 0.0)
                y_k0 = ys[k - 1] if k > 0 else y
                step = tau * (grid[k] - (grid[k - 1] if k > 0 else 0.0))
                sign_before = self.sign.copy()
                tau_ev, y_ev, fired = loc.locate(y_k0, u, step, t_k0, crossed, self.sign, ys[k], self._p)
                return k, Crossing(t_k0 + tau_ev, y_ev, fired, sign_before)
            self.sign = np.where(armed & (gs[k] != 0), np.sign(gs[k]), self.sign)
        return len(grid), None

    def after_event(self, y: np.ndarray, u: np.ndarray, fired: list[int], sign_before: np.ndarray) -> None:
        """New signs after an event at ``y`` with the new modes ``u``; the roots that fired are disarmed
        (a disarmed root sits on zero: it keeps its post-event sign)."""
        new_sign = self._locator.post_signs(self._locator.roots(y, u, self._p), fired, sign_before, u)
        new_sign[~self.armed] = self.sign[~self.armed]
        self.sign = new_sign
        self.armed[fired] = False

    def after_step(self, g: np.ndarray) -> None:
        """New signs after a step without event, from the roots ``g`` at its end."""
        self.sign = np.where(self.armed & (g != 0), np.sign(g), self.sign)


def hermite_root(g0: float, s0: float, g1: float, s1: float) -> float:
    """Smallest root in (0, 1) at which the cubic Hermite interpolant with values g0, g1 and slopes s0, s1
    (per unit interval) changes sign; -1 when there is none.

    p(s) = (2s^3 - 3s^2 + 1) g0 + (s^3 - 2s^2 + s) s0 + (-2s^3 + 3s^2) g1 + (s^3 - s^2) s1.  The interval
    is cut at the roots of p' (closed form) into pieces on which p is monotone; the first piece whose ends
    have opposite signs holds the root, found by Newton steps kept inside the piece's bracket (bisection
    otherwise) to 1e-14 (``_monotone_root``).  In floats: 5 us a call against 110 us for ``numpy.roots``
    of the companion matrix; this runs at every event of the simulator."""
    c3, c2, c1, c0 = 2 * g0 + s0 - 2 * g1 + s1, -3 * g0 - 2 * s0 + 3 * g1 - s1, s0, g0

    def p(s: float) -> float:
        return ((c3 * s + c2) * s + c1) * s + c0

    def dp(s: float) -> float:
        return (3 * c3 * s + 2 * c2) * s + c1

    cuts = [0.0]
    a, b, c = 3 * c3, 2 * c2, c1  # p'(s) = a s^2 + b s + c
    if a != 0.0:
        disc = b * b - 4 * a * c
        if disc > 0.0:
            q = -0.5 * (b + math.copysign(math.sqrt(disc), b))  # the stable pair of roots
            cuts += sorted(r for r in (q / a, c / q if q != 0.0 else math.inf) if 0.0 < r < 1.0)
    elif b != 0.0 and 0.0 < -c / b < 1.0:
        cuts.append(-c / b)
    cuts.append(1.0)
    # the first sign change along the cuts (a value exactly zero at a cut is the root if the sign changes
    # across it; a zero that only touches is not a crossing)
    sign_ref, lo, zero_at = p(0.0), 0.0, None
    for cut in cuts[1:]:
        value = p(cut)
        if value == 0.0:
            if cut < 1.0 and zero_at is None:
                zero_at = cut
            continue
        if sign_ref == 0.0 or (value < 0.0) == (sign_ref < 0.0):
            sign_ref, lo, zero_at = value, cut, None
            continue
        return zero_at if zero_at is not None else _monotone_root(p, dp, lo, cut, sign_ref < 0.0)
    return -1.0


def _monotone_root(p, dp, lo: float, hi: float, negative_at_lo: bool) -> float:
    """The root of ``p`` in [lo, hi], where p is monotone and changes sign (negative at lo if
    ``negative_at_lo``): Newton steps kept inside the shrinking bracket, bisection otherwise, to 1e-14."""
    p_lo, p_hi = p(lo), p(hi)
    x = lo - p_lo * (hi - lo) / (p_hi - p_lo)  # secant start
    for _ in range(60):
        px = p(x)
        if px == 0.0:
            return x
        if (px < 0.0) == negative_at_lo:
            lo = x
        else:
            hi = x
        d = dp(x)
        nxt = x - px / d if d != 0.0 else 0.5 * (lo + hi)
        if not lo < nxt < hi:
            nxt = 0.5 * (lo + hi)
        if abs(nxt - x) <= 1e-14:
            return nxt
        x = nxt
    return x
