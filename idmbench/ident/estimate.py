"""``identify``: k, c, d from piezo-rig recordings and mu from IDM recordings (thesis Ch. 2.3).

What the estimator sees: the recordings (columns plus ``setup``/``fs_hz``/``optics_n``) and the
model (:class:`~idmbench.model.params.PlantParams`) for the quantities it does not identify:
M, m, g, the amplifier corner, and k, c, d when there are no piezo recordings. Never the
device profile that made the recordings.

Estimates come from output-error least squares (simulate the whole nominal chain, minimise the
position error); the thesis's finite-difference WRLS is computed on the same piezo data and
reported beside them, with the reason it is biased.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np


from idmbench.ident._blas import single_threaded_blas
from idmbench.ident.errors import IdentificationError
from idmbench.ident.prepare import Prepared, prepare_all
from idmbench.ident.rig import RigFit, fit_rig
from idmbench.ident.slider import MuFit, fit_mu
from idmbench.ident.stats import autocorr_time
from idmbench.ident.thesis import backward_difference_bias, thesis_identify
from idmbench.model.params import PlantParams
from idmbench.recording import Recording, read_recordings

MAX_REL_STDERR = 0.2
"""A parameter whose relative standard error exceeds this is reported as not identifiable."""

RMS_WARN_RATIO = 3.0
"""Warn when a recording's fit rms exceeds this many times the measurement noise floor."""

HAC_LAG = 50
"""Bartlett bandwidth of the correlated-residual stderr, ticks (2.5 ms: ~5 rig periods)."""


@dataclass
class IdentResult:
    """Everything ``identify`` found (SI units). See :meth:`as_json` for the layout."""

    params: dict[str, float]
    stderr: dict[str, float]
    stderr_white: dict[str, float]
    method: str
    fit_rms_m: float
    noise_floor_m: float | None
    quantisation_rms_m: float | None
    model: PlantParams
    fixed: dict[str, float]
    modes: dict
    thesis: dict | None
    recordings: list[dict]
    warnings: list[str] = field(default_factory=list)
    residual_autocorr_ticks: dict[str, float] = field(default_factory=dict)

    def ci95(self) -> dict[str, list[float]]:
        return {k: [v - 1.96 * self.stderr[k], v + 1.96 * self.stderr[k]] for k, v in self.params.items()}

    def as_json(self) -> dict:
        return {
            "params": dict(self.params),
            "stderr": dict(self.stderr),
            "stderr_white": dict(self.stderr_white),
            "ci95": self.ci95(),
            "method": self.method,
            "fit_rms_m": self.fit_rms_m,
            "noise_floor_m": self.noise_floor_m,
            "quantisation_rms_m": self.quantisation_rms_m,
            "residual_autocorr_ticks": dict(self.residual_autocorr_ticks),
            "fixed": dict(self.fixed),
            "modes": self.modes,
            "thesis": self.thesis,
            "recordings": list(self.recordings),
            "warnings": list(self.warnings),
            "stderr_note": STDERR_NOTE,
        }


STDERR_NOTE = (
    "stderr: Newey-West (Bartlett, 50-tick lag) sandwich from the Jacobian and the residuals, robust "
    "to short-range correlated residuals (quantisation of slow or held positions); stderr_white "
    "assumes independent residuals. mu's stderr includes the propagated uncertainty of the "
    "identified k, c, d (or is conditional on the model's k, c, d). Neither covers model error: "
    "trust them only when fit_rms_m is close to noise_floor_m.")


load_recordings = read_recordings  # the name identify's callers know


def _rms(a: np.ndarray) -> float:
    return math.sqrt(float(np.einsum("i,i->", a, a)) / max(1, len(a)))


def _modes(k: float, c: float, m_big: float, m: float, fs: float, cov_kc: np.ndarray | None) -> dict:
    """Natural frequency and damping ratio of the rig (omega_n = sqrt(k/m)) and of the free IDM
    (eq. 2.14-2.16), with delta-method stderrs when cov(k, c) is given."""

    def pack(wn: float, zeta: float, g_wn: np.ndarray, g_z: np.ndarray) -> dict:
        out = {"omega_n_rad_s": wn, "f_n_hz": wn / (2 * math.pi), "zeta": zeta,
               "f_d_hz": wn * math.sqrt(max(0.0, 1 - zeta ** 2)) / (2 * math.pi),
               "omega_n_dt_rad": wn / fs}
        if cov_kc is not None:
            out["f_n_hz_stderr"] = math.sqrt(float(g_wn @ cov_kc @ g_wn)) / (2 * math.pi)
            out["zeta_stderr"] = math.sqrt(float(g_z @ cov_kc @ g_z))
        return out

    wn_r = math.sqrt(k / m)
    z_r = c / (2 * math.sqrt(k * m))
    rig = pack(wn_r, z_r, np.array([wn_r / (2 * k), 0.0]), np.array([-z_r / (2 * k), z_r / c if c else 0.0]))
    m_red = m_big * m / (m_big + m)  # reduced mass: omega_n^2 = k (M+m)/(M m) (eq. 2.14)
    wn_i = math.sqrt(k / m_red)
    z_i = c / 2 * math.sqrt((m_big + m) / (k * m_big * m))  # eq. 2.16
    idm = pack(wn_i, z_i, np.array([wn_i / (2 * k), 0.0]), np.array([-z_i / (2 * k), z_i / c if c else 0.0]))
    return {"rig": rig, "idm": idm}


def identify(recordings: list[Recording], model: PlantParams | None = None) -> IdentResult:
    """Identify what the recordings determine; raises IdentificationError when they cannot.

    recordings : piezo-rig (``setup: piezo``) and/or IDM (``setup: idm``) recordings
    model : fixed quantities (M, m, g, amp_cutoff_hz; k, c, d without piezo recordings),
        default the nominal bench
    """
    # thousands of tiny expm/solves: OpenBLAS threads only cost here (see _blas.py)
    with single_threaded_blas():
        return _identify(recordings, model or PlantParams())


def _identify(recordings: list[Recording], model: PlantParams) -> IdentResult:
    preps = prepare_all(recordings)
    fs = preps[0].fs_hz
    # A canonical order for the fits: the least-squares and bounded searches turn ulp-level
    # differences of summation order into ~1e-8 of the result, and identify should give the
    # same answer however the recordings were listed (e.g. by the run or from the folder).
    canonical = sorted(preps, key=lambda p: (p.name, len(p.x)))
    rig_p = [p for p in canonical if p.setup == "piezo"]
    idm_p = [p for p in canonical if p.setup == "idm"]
    warnings: list[str] = []
    for p in preps:
        if not p.complete:
            warnings.append(f"{p.name}: partial recording (complete: false), used as far as it goes")

    params: dict[str, float] = {}
    se: dict[str, float] = {}
    se_w: dict[str, float] = {}
    rec_info: dict[int, dict] = {}  # by id() of the Prepared: names need not be unique
    autocorr: dict[str, float] = {}
    method_parts = []
    rig: RigFit | None = None
    thesis = None
    current = model

    if rig_p:
        rig = fit_rig([p.x for p in rig_p], [p.v for p in rig_p], model.m, model.amp_cutoff_hz, fs, HAC_LAG)
        _check_rig(rig, rig_p)
        sw = np.sqrt(np.diag(rig.cov_white))
        sh = np.sqrt(np.diag(rig.cov_hac))
        for i, name in enumerate(("k", "c", "d")):
            params[name] = (rig.k, rig.c, rig.d)[i]
            se[name] = float(sh[i])
            se_w[name] = float(sw[i])
        current = current.with_(k=rig.k, c=rig.c, d=rig.d)
        autocorr["piezo"] = rig.autocorr_ticks
        method_parts.append("k, c, d: output-error least squares on the piezo rig (exact zero-order-hold "
                            "state-space simulation of the 8-bit DA, amplifier low-pass and piezo; laser "
                            "zero and initial piezo voltage free per recording)")
        for p, r, v0 in zip(rig_p, rig.resid, rig.v_init):
            rec_info[id(p)] = {"rms_m": _rms(r), "v_init_v": float(v0)}
        # the thesis's recursive estimator, in the order the recordings were given (its
        # forgetting makes the result depend on it)
        given = [p for p in preps if p.setup == "piezo"]
        th = thesis_identify([(p.x, p.v) for p in given], model.m, fs, given[0].settle)
        thesis = th.as_dict(model.m)
        thesis["predicted_from_refined"] = backward_difference_bias(rig.k, rig.c, model.m, fs)
        thesis["rel_error_vs_refined"] = {"k": th.k / rig.k - 1, "c": th.c / rig.c - 1, "d": th.d / rig.d - 1}
        thesis["why"] = ("eq. 2.17 replaces derivatives by backward differences over one 50 us tick, but the "
                         f"rig rings at omega_n*dt = {math.sqrt(rig.k / model.m) / fs:.2f} rad per sample: "
                         "the difference model maps the sampled poles p to s' = (1 - 1/p)/dt, whose real "
                         "part is positive here (negative damping) and whose modulus overstates k. An exact "
                         "zero-order-hold model (used by the refined fit) has no such bias.")

    mu_fit: MuFit | None = None
    if idm_p:
        mu_fit = fit_mu([p.x for p in idm_p], [p.v for p in idm_p], fs, current,
                        rig.cov_white if rig else None, rig.cov_hac if rig else None, HAC_LAG)
        if mu_fit.stderr > MAX_REL_STDERR * mu_fit.mu:
            raise IdentificationError(
                f"not identifiable: mu: relative standard error {mu_fit.stderr / mu_fit.mu:.0%} "
                f"(the IDM recordings hardly depend on friction)")
        params["mu"] = mu_fit.mu
        se["mu"] = mu_fit.stderr
        se_w["mu"] = mu_fit.stderr_white
        current = current.with_(mu=mu_fit.mu)
        all_r = np.concatenate(mu_fit.resid)
        segs, a = [], 0
        for r in mu_fit.resid:
            segs.append((a, a + len(r)))
            a += len(r)
        autocorr["idm"] = autocorr_time(all_r, segs, HAC_LAG)
        src = "the piezo-rig fit" if rig else "the model (no piezo recordings)"
        method_parts.append(f"mu: output-error least squares on the IDM recordings (exact stick-slip plant, "
                            f"k, c, d from {src}; laser zero free per recording)")
        if not rig:
            warnings.append("k, c, d taken from the model (no piezo recordings): mu and its stderr are "
                            "conditional on them")
        for p, r, pre in zip(idm_p, mu_fit.resid, mu_fit.prefixed):
            rec_info[id(p)] = {"rms_m": _rms(r), "initial_state": f"rest at {p.v[0]:g} V" if pre else "rest at 0 V"}

    # noise floor: pooled over the settled holds of all recordings
    num = sum((p.floor_m or 0.0) ** 2 * p.hold_samples for p in preps if p.floor_m is not None)
    den = sum(p.hold_samples for p in preps if p.floor_m is not None)
    floor = math.sqrt(num / den) if den else None
    counts = {p.count_m for p in preps}
    q = (counts.pop() / math.sqrt(12.0)) if len(counts) == 1 and None not in counts else None
    resid_all = np.concatenate(([np.concatenate(rig.resid)] if rig else [])
                               + ([np.concatenate(mu_fit.resid)] if mu_fit else []))
    recs_out = []
    for p in preps:
        info = {"name": p.name, "setup": p.setup, "samples": len(p.x), "fs_hz": p.fs_hz, "drive": p.drive_kind,
                "noise_floor_m": p.floor_m, "quantisation_rms_m": p.quantisation_rms_m, **rec_info[id(p)]}
        # what a correct model leaves: the hold noise, but never less than the quantisation
        # (a noise-free sensor is flat in holds, yet quantises the motion by count/sqrt(12))
        ref = max(p.floor_m or floor or 0.0, p.quantisation_rms_m or 0.0) or None
        info["rms_over_floor"] = info["rms_m"] / ref if ref else None
        if ref and info["rms_m"] > RMS_WARN_RATIO * ref:
            warnings.append(f"{p.name}: fit rms {info['rms_m'] * 1e9:.3g} nm is {info['rms_m'] / ref:.1f}x the "
                            f"noise floor {ref * 1e9:.3g} nm: the model does not explain this recording "
                            f"(unmodelled effects, or fixed parameters that are off)")
        recs_out.append(info)
    if any("does not explain" in w for w in warnings):
        warnings.append("with a misfit the stderrs understate the uncertainty: they assume the model is right")
    if floor is None:
        warnings.append("no settled holds in the recordings: noise floor unknown"
                        + (" (quantisation rms given instead)" if q else ""))

    fixed = {"M": model.M, "m": model.m, "g": model.g, "amp_cutoff_hz": model.amp_cutoff_hz}
    for name in ("k", "c", "d", "mu"):
        if name not in params:
            fixed[name] = getattr(model, name)
    cov_kc = rig.cov_hac[:2, :2] if rig else None
    modes = _modes(current.k, current.c, current.M, current.m, fs, cov_kc)
    modes["source"] = "identified k, c" if rig else "the model's k, c"
    return IdentResult(params=params, stderr=se, stderr_white=se_w, method="; ".join(method_parts),
                       fit_rms_m=_rms(resid_all), noise_floor_m=floor, quantisation_rms_m=q, model=current,
                       fixed=fixed, modes=modes, thesis=thesis, recordings=recs_out, warnings=warnings,
                       residual_autocorr_ticks=autocorr)


def _check_rig(rig: RigFit, preps: list[Prepared]) -> None:
    names = ", ".join(p.name for p in preps)
    if rig.d <= 0:
        raise IdentificationError(f"not identifiable: inconsistent: the piezo recordings ({names}) give a "
                                  f"gain d = {rig.d:.3g} m/V <= 0")
    sh = np.sqrt(np.diag(rig.cov_hac))
    rel = sh / np.abs([rig.k, rig.c, rig.d])
    bad = [f"{n} ({r:.0%})" for n, r in zip(("k", "c", "d"), rel) if not (r <= MAX_REL_STDERR)]
    if bad:
        raise IdentificationError(
            f"not identifiable: {', '.join(bad)} relative standard error on the piezo recordings ({names}): "
            f"they do not excite the rig's resonance enough (add a step or a fast edge)")
