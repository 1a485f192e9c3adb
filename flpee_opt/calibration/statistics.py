"""Statistics of a fit (of the exact model at the estimate) and the result types.

Covariance ``s^2 (S^T S)^-1`` with the residual variance ``s^2 = sum r^2 / (n - n_q)`` (Gauss-Newton covariance
scaled by the residual variance), correlation matrix, residual RMS per channel, Ljung-Box whiteness test, and
warnings for unidentifiable setups (near-singular normalised information matrix, |correlation| above the limit,
relative standard error above the limit, estimate on a bound) and for non-white residuals (IPOPT converging is
not the same as a good fit).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from ..model import Engine

if TYPE_CHECKING:
    from .exact import Refinement
    from .layout import DecisionLayout
    from .problem import Problem


@dataclass
class RecordFitResult:
    name: str
    t: np.ndarray
    data: dict[str, np.ndarray]  # SI, NaN where masked
    model: dict[str, np.ndarray]  # measurement model (with offset and float) at every sample
    residual: dict[str, np.ndarray]  # data - model (SI), NaN where masked
    bare: dict[str, np.ndarray]  # the model output alone (no offset, no float artefact)
    noise: dict[str, float]
    units: dict[str, str]
    x0: np.ndarray  # estimated scaled initial state
    p: np.ndarray  # parameter vector of the record at the estimates


@dataclass
class CalibrationResult:
    parameters: dict[str, dict[str, Any]]
    per_record: dict[str, dict[str, dict[str, Any]]]
    nuisance: dict[str, dict[str, Any]]
    correlation: dict[str, Any]
    residual_rms: dict[str, float]
    residuals: dict[str, dict[str, dict[str, Any]]]
    identifiable: bool
    warnings: list[str]
    solver: dict[str, Any]
    model_error: dict[str, dict[str, dict[str, float]]]
    information: dict[str, Any]
    fits: list[RecordFitResult]
    engine: Engine

    def estimate(self, path: str) -> float:
        return self.parameters[path]["estimate"]

    def std_error(self, path: str) -> float:
        return self.parameters[path]["std_error"]

    def parameter_vector(self) -> np.ndarray:
        """The engine's parameter vector (its file and the fit's overrides) with the fitted shared parameters:
        the model that ``calibrated.yaml`` gives."""
        p = np.asarray(self.engine.p_values, dtype=float).copy()
        for path, e in self.parameters.items():
            p[self.engine.param_index(path)] = e["estimate"]
        return p

    def to_dict(self) -> dict[str, Any]:
        return {"parameters": self.parameters, "per_record": self.per_record, "nuisance": self.nuisance,
                "correlation": self.correlation, "residual_rms": self.residual_rms, "residuals": self.residuals,
                "identifiable": self.identifiable, "warnings": self.warnings, "solver": self.solver,
                "model_error": self.model_error, "information": self.information}


def normalised_inverse(S: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Eigenvalues/vectors of the normalised information matrix D^-1/2 S^T S D^-1/2 and (S^T S)^-1 computed from
    them (eigenvalues floored at 1e-14 of the largest, so that a singular matrix gives huge, not failing, errors)."""
    fisher = S.T @ S
    if fisher.size == 0:
        return np.zeros(0), np.zeros((0, 0)), np.zeros((0, 0))
    d = np.sqrt(np.maximum(np.diag(fisher), 1e-300))
    evals, evecs = np.linalg.eigh(fisher / np.outer(d, d))
    floor = 1e-14 * max(float(evals[-1]), 1e-300)
    inv = (evecs / np.maximum(evals, floor)) @ evecs.T
    return evals, evecs, inv / np.outer(d, d)


@dataclass
class Covariance:
    """Of the scaled unknowns: eigen-decomposition of the normalised information matrix, standard errors
    (infinite along its null space), correlation, residual variance and degrees of freedom."""

    evals: np.ndarray
    evecs: np.ndarray
    std: np.ndarray
    corr: np.ndarray
    s2: float
    dof: int

    @property
    def lam_max(self) -> float:
        return max(float(self.evals[-1]), 1e-300) if len(self.evals) else 1.0

    @property
    def condition(self) -> float:
        return self.lam_max / max(float(self.evals[0]), 1e-300)


def covariance(S: np.ndarray, r: np.ndarray) -> Covariance:
    nq = S.shape[1]
    dof = max(len(r) - nq, 1)
    evals, evecs, fisher_inv = normalised_inverse(S)
    lam_max = max(float(evals[-1]), 1e-300) if nq else 1.0
    s2 = float(r @ r) / dof
    cov = s2 * fisher_inv
    std = np.sqrt(np.maximum(np.diag(cov), 0.0))
    null = evals < 1e-12 * lam_max
    if np.any(null):
        std[np.abs(evecs[:, null]).max(axis=1) > 0.1] = math.inf
    sd = np.where(std > 0, std, 1.0)
    corr = cov / np.outer(sd, sd)
    np.fill_diagonal(corr, 1.0)
    return Covariance(evals, evecs, std, corr, s2, dof)


def identifiability(layout: DecisionLayout, cov: Covariance, est: np.ndarray, se: np.ndarray,
                    correlation_limit: float, relative_error_limit: float) -> tuple[bool, list[str]]:
    """Whether the data determine every estimated quantity, and the warnings that say why not (and about
    estimates on a bound)."""
    names = layout.names
    warnings: list[str] = []
    identifiable = True
    if len(cov.evals) and cov.evals[0] < 1e-8 * cov.lam_max:
        identifiable = False
        v = cov.evecs[:, 0]
        top = np.argsort(-np.abs(v))[:3]
        combo = " + ".join(f"{v[k]:+.2f} {names[k]}" for k in top if abs(v[k]) > 0.05)
        warnings.append(f"NOT IDENTIFIABLE: the information matrix is near-singular (condition number "
                        f"{cov.condition:.2e}); the data do not determine the combination {combo} (normalised directions)")
    core = layout.of_kind("shared", "per_record", "float", "offset")
    for a_i, a in enumerate(core):
        for b in core[a_i + 1:]:
            if abs(cov.corr[a, b]) > correlation_limit:
                identifiable = False
                warnings.append(f"NOT IDENTIFIABLE: {names[a]} and {names[b]} are correlated (rho = {cov.corr[a, b]:+.3f}, "
                                f"|rho| > {correlation_limit}): the data determine only a combination of them; fix "
                                "one, or add a record that separates them")
    for k in layout.of_kind("shared", "per_record"):
        entry = layout.entries[k]
        rel = se[k] / abs(est[k]) if est[k] != 0 else math.inf
        if not math.isfinite(se[k]) or rel > relative_error_limit:
            identifiable = False
            warnings.append(f"NOT IDENTIFIABLE: {names[k]} is poorly determined (estimate {est[k]:.4g} +- {se[k]:.3g}, "
                            f"relative standard error {rel:.0%} > {relative_error_limit:.0%})")
        lo, hi = entry.lower, entry.upper
        tol = 1e-6 * max(abs(est[k]), entry.scale)
        if (math.isfinite(lo) and est[k] - lo < tol) or (math.isfinite(hi) and hi - est[k] < tol):
            warnings.append(f"{names[k]} = {est[k]:.6g} lies on its bound [{lo:.6g}, {hi:.6g}]: the standard "
                            "error assumes an interior optimum and is not meaningful; widen the bound or fix the "
                            "parameter")
    return identifiable, warnings


def ljung_box(rn: np.ndarray) -> tuple[np.ndarray, float, int, float]:
    """Autocorrelations, Ljung-Box statistic, number of lags (min(20, n/5)) and p-value of residuals ``rn``."""
    from scipy.stats import chi2

    n = len(rn)
    m_lags = int(min(20, max(1, n // 5)))
    rc = rn - rn.mean()
    denom = float(rc @ rc) or 1.0
    acf = np.array([float(rc[:-k] @ rc[k:]) / denom for k in range(1, m_lags + 1)])
    qlb = float(n * (n + 2) * np.sum(acf ** 2 / (n - np.arange(1, m_lags + 1))))
    return acf, qlb, m_lags, float(chi2.sf(qlb, m_lags))


def residual_statistics(problem: Problem, layout: DecisionLayout, exact, r: np.ndarray, p_rec: np.ndarray,
                        x0_rec: np.ndarray) -> tuple[dict, dict[str, float], list[RecordFitResult], list[str]]:
    """Per record and channel: RMS, mean, whiteness; the residual RMS per channel over all records; the fits
    (data, model, residual at every sample); warnings about the noise level and non-white residuals."""
    opts = problem.options
    stats: dict[str, dict[str, dict[str, Any]]] = {}
    per_channel_sq: dict[str, list[float]] = {}
    fits: list[RecordFitResult] = []
    warnings, white_fail = [], []
    for ri, rd in enumerate(problem.records):
        rec = rd.record
        pos = layout.res_slices[ri][0]
        stats[rd.name] = {}
        fit_model, fit_res, fit_data, fit_bare = {}, {}, {}, {}
        for ci, rc, _gidx, y, sigma in rd.channels:
            name = problem.channel_list[ci]
            n = len(y)
            rn = r[pos: pos + n] / math.sqrt(problem.channel_fit[name].weight)  # (data - model) / sigma
            pos += n
            res_si = rn * sigma
            rms = float(np.sqrt(np.mean(res_si ** 2)))
            per_channel_sq.setdefault(name, []).extend((res_si ** 2).tolist())
            acf, qlb, m_lags, pval = ljung_box(rn)
            white = pval >= opts.whiteness_alpha
            stats[rd.name][name] = {
                "rms": rms, "rms_over_noise": rms / sigma, "mean": float(res_si.mean()), "noise": sigma,
                "samples": n, "lag1_autocorrelation": float(acf[0]) if len(acf) else 0.0,
                "ljung_box_q": qlb, "ljung_box_lags": m_lags, "ljung_box_p": pval, "white": white,
                "unit": rc.unit_si,
            }
            if not white:
                white_fail.append(f"{rd.name}/{name} (lag-1 autocorrelation {acf[0]:+.2f}, Ljung-Box p = {pval:.1e})")
            if rms / sigma > 1.5 or rms / sigma < 0.67:
                warnings.append(f"record {rd.name!r}, channel {name!r}: residual RMS is {rms / sigma:.2f} x the stated "
                                f"sensor noise ({sigma:.3g} {rc.unit_si}): the noise level in the metadata "
                                f"{'is underestimated or the model misses something' if rms > sigma else 'is overestimated'}")
            model = exact.model[ri][name]
            data = np.where(rec.mask[name], rec.values[name], np.nan)
            fit_model[name], fit_data[name], fit_res[name] = model, data, data - model
            fit_bare[name] = exact.bare[ri][name]
        fits.append(RecordFitResult(rd.name, rec.t.copy(), fit_data, fit_model, fit_res, fit_bare,
                                    {k: rec.noise[k] for k in fit_model},
                                    {k: problem.resolved[k].unit_si for k in fit_model}, x0_rec[:, ri].copy(),
                                    p_rec[:, ri].copy()))
    if white_fail:
        warnings.append("IPOPT converged, but the residuals are not white in " + "; ".join(white_fail) + ": the model "
                        "misses a systematic effect (or the noise is coloured), so the fit is not as good as the "
                        "solver status suggests and the standard errors are optimistic")
    residual_rms = {k: float(np.sqrt(np.mean(v))) for k, v in per_channel_sq.items()}
    return stats, residual_rms, fits, warnings


def tables(problem: Problem, layout: DecisionLayout, est: np.ndarray, se: np.ndarray) -> tuple[dict, dict, dict]:
    """The estimates of the shared parameters, the per-record parameters and the nuisance quantities (offsets,
    float gains, free initial states in SI)."""

    def entry(k: int, initial: float, unit: str, lower: float, upper: float) -> dict[str, Any]:
        e, s = float(est[k]), float(se[k])
        return {"estimate": e, "std_error": s, "initial": initial, "unit": unit, "lower": lower, "upper": upper,
                "relative_std_error": s / abs(e) if e != 0 else math.inf}

    units = {fp.path: fp.unit for fp in problem.parameters}
    params, per_record, nuisance = {}, {}, {}
    for k, e in enumerate(layout.entries):
        if e.kind == "shared":
            params[e.path] = entry(k, e.initial, units[e.path], e.lower, e.upper)
        elif e.kind == "per_record":
            per_record.setdefault(problem.records[e.record].name, {})[e.path] = entry(
                k, e.initial, units[e.path], e.lower, e.upper)
        elif e.kind == "offset":
            nuisance[e.name] = entry(k, 0.0, problem.resolved[e.channel].unit_si, -math.inf, math.inf)
        elif e.kind == "float":
            nuisance[e.name] = entry(k, 0.0, "s^2", -math.inf, math.inf)
        else:
            scale = float(problem.engine.x_scale[e.state])
            x = entry(k, math.nan, problem.engine.states[e.state].unit, -math.inf, math.inf)
            x["estimate"] *= scale
            x["std_error"] *= scale
            nuisance[e.name] = x
    return params, per_record, nuisance


def analyse(problem: Problem, layout: DecisionLayout, nlp, refinement: Refinement, w: np.ndarray,
            model_error: dict) -> CalibrationResult:
    """The result at the refined estimate: statistics of the exact model there (module docstring)."""
    opts = problem.options
    w = w.copy()
    w[: layout.nq] = refinement.q
    r = refinement.exact.r
    cov = covariance(refinement.S, r)
    est = refinement.q * layout.q_scale
    se = cov.std * layout.q_scale
    identifiable, id_warnings = identifiability(layout, cov, est, se, opts.correlation_limit, opts.relative_error_limit)
    res_stats, residual_rms, fits, res_warnings = residual_statistics(
        problem, layout, refinement.exact, r, nlp.record_parameters(w), nlp.record_initial_states(w))
    params, per_record, nuisance = tables(problem, layout, est, se)
    information = {"eigenvalues_normalised": cov.evals.tolist(), "condition_number": cov.condition,
                   "residual_variance": cov.s2, "degrees_of_freedom": cov.dof,
                   "exact_refinement": refinement.info}
    warnings = list(problem.setup_warnings) + id_warnings + res_warnings
    if not refinement.info.get("converged", True):
        warnings.append("the Gauss-Newton refinement on the exact stick-slip model did not converge (see "
                        "information.exact_refinement): the estimate may sit where the column makes one swing "
                        "more or less before sticking; check the fit plots")
    return CalibrationResult(
        parameters=params, per_record=per_record, nuisance=nuisance,
        correlation={"names": list(layout.names), "matrix": cov.corr.tolist()},
        residual_rms=residual_rms, residuals=res_stats, identifiable=identifiable, warnings=warnings,
        solver={"objective": 0.5 * float(r @ r)}, model_error=model_error, information=information, fits=fits,
        engine=problem.engine)
