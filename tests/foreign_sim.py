"""A "foreign" simulator of the piezo stick-slip bench, written independently of ``idmbench.model``.

It stands in for recordings made by *other* tools: its own numerics and its own forms of the
physics a nominal model leaves out, so ``idmbench diagnose`` can be tested on data it was not
built from. It uses nothing of idmbench but :mod:`idmbench.recording` (to return and write
recordings in the documented CSV format).

Plant (SI units)
----------------
* 20 kHz ticks; the 8-bit DA code (0..255 = 0..100 V) is held over each tick.
* Amplifier: first-order low-pass (corner ``amp_hz``) -> ``Va``; piezo extension ``l = d Va``.
* IDM (setup ``"idm"``, laser on the slider x1): slider M, counter-mass m, piezo spring k and
  damper c between them. Force on the slider ``Fp = k (x2 - x1 - l) + c (v2 - v1 - ldot)``, the
  counter-mass feels ``-Fp``. Coulomb friction on the slider, normal force ``(M + m) g``, with
  true sticking.
* Piezo rig (setup ``"piezo"``, laser on the counter-mass x2): base clamped (x1 = 0).
* Sensor: Gaussian noise (``noise_m`` rms, seeded), then rounding to interferometer counts.

Numerics
--------
Classical RK4 at a fixed step (default 0.5 us, an integer fraction of the tick) on the state
``[x1, v1, x2, v2, Va, dVa/dt, h, Fh, Ff]``, with an explicit stick/slip mode (stuck, sliding +,
sliding -; with pre-sliding friction one free mode, no events: Ff the friction force (Dahl) or
the bristle deflection z (LuGre)). Mode switches are located *inside* the step: breakaway where the excess of the
applied force over static friction crosses zero, stop where the slider velocity crosses zero,
both by Illinois regula falsi on the RK4 step length from the step's start. At a stop the
velocity is set to zero and the net force decides at once: stick, or reverse (no lingering).
Creep is a superposition of logarithmic responses to every past change of the commanded
voltage, evaluated at the tick instants by FFT convolution and interpolated within a tick.

Effects (``ForeignBench.effects = {name: {param: value}}``; all optional, see EFFECTS)
-----------------------------------------------------------------------------------
``bouc_wen``          alpha, beta [1/V], gamma [1/V], gain: l = gain d (Va - h),
                      dh/dt = alpha dVa/dt - beta |dVa/dt| h - gamma dVa/dt |h|; gain 0 = auto (the
                      virgin 0 -> 100 V rise keeps its nominal extension d 100 V)
``log_creep``         gamma [fraction per decade], t0_s: l += gamma d sum_j dV_j log10(1 + (t - t_j)/t0),
                      dV_j the changes of the commanded voltage at the tick instants t_j
``exp_creep``         a1, tau1_s, a2, tau2_s: l += d sum_j dV_j (a1 (1 - exp(-(t - t_j)/tau1)) + a2 (...tau2))
``asym_creep``        a_up, tau_up_s, a_down, tau_down_s: as exp_creep with one exponential, the rises
                      dV_j > 0 relaxing by a_up over tau_up, the falls by a_down over tau_down
``poly_nonlinearity`` a2, gain: l = gain d (Va + a2 Va^2 / 100 V); gain 0 = auto 1/(1 + a2) (the
                      100 V extension stays d 100 V; the deviation from the chord is a2/(4 (1 + a2)))
``stribeck_exp``      mu_s, mu_k, v_s [m/s]: mu(v) = mu_k + (mu_s - mu_k) exp(-(v/v_s)^2), breakaway at mu_s
                      (mu_k None = the bench's mu; with asym_friction the ratio mu_s/mu_k scales both sides)
``tilt``              angle_deg: gravity -(mass) g sin(a) along the guide on both masses (positive =
                      uphill forward), normal force (M + m) g cos(a)
``asym_friction``     mu_fwd, mu_bwd: friction coefficient by sliding direction (and breakaway side)
``viscous``           b [N s/m]: -b v1 on the sliding slider
``cable``             F0 [N], L [m], x0 [m], hyst_N [N], hyst_k [N/m]:
                      F = -F0 tanh((x1 - x0)/L) - Fh, Fh a Dahl element (dFh/dt = hyst_k v (1 - Fh/hyst_N sgn v))
``slew``              rate_v_per_us: amplifier dVa/dt clipped to +-rate (first-order amplifier only)
``amp_2nd_order``     f_hz, zeta: amplifier second-order low-pass instead of first order
``guide_waviness``    a, lambda_m, phase_rad: mu(x) = mu (1 + a sin(2 pi x / lambda + phase))
``mass_change``       extra_kg: payload on the slider (inertia and normal force (M + extra + m) g)
``floor_vibration``   accel_m_s2, freq_hz, phase_rad, random_phase: the floor (guide and laser) accelerates
                      a(t) = accel sin(2 pi f t + phase); in the guide's frame both masses feel -mass a(t).
                      random_phase 1: each recording starts at its own phase (seeded by its drive)
``detent``            F_N, lambda_m, phase_rad: a force periodic along the guide on the slider,
                      -F sin(2 pi x / lambda + phase) (a magnetic detent or cogging)
``dahl_presliding``   sigma0 [N/m], n: pre-sliding friction, Dahl's generalised model (Dahl 1976) in
                      place of Coulomb's: the friction force F on the slider is a state,
                      dF/dx = sigma0 |1 - F/Fc sgn v|^n sgn(1 - F/Fc sgn v), Fc = mu N (the kinetic mu of
                      the sliding direction, with asym_friction / guide_waviness); no stuck mode (the
                      slider always moves, by ~Fc / sigma0 elastically below breakaway); n = 1 is the
                      classic Dahl model, n > 1 approaches Fc algebraically (slower) once it slides.
                      Ignores stribeck_exp's static excess (Dahl has no static peak)
``lugre_presliding``  sigma0 [N/m], sigma1 [N s/m], sigma2 [N s/m], fs_ratio [-], v_s [m/s]: pre-sliding
                      friction, the LuGre model (Canudas de Wit et al. 1995) in place of Coulomb's: bristles
                      of mean deflection z, dz/dt = v - sigma0 |v| z / g(v), g(v) = Fc + (Fs - Fc) exp(-(v/v_s)^2),
                      F = sigma0 z + sigma1 dz/dt + sigma2 v on the slider; Fc = mu N (as dahl_presliding),
                      Fs = fs_ratio Fc. No stuck mode; integrated with the rest (z a state of the same RK4,
                      no events). Steady sliding at v: F = g(v) sgn v + sigma2 v; at rest the contact is a
                      spring sigma0 (with the damper sigma1) for deflections well below Fc / sigma0.
                      Not with dahl_presliding; ignores stribeck_exp (it has its own Stribeck curve)

Nuisances are the bench's own fields (k, c, mu, d, M, m, amp_hz). Effects compose (gains multiply).
The default magnitudes in EFFECTS are the recommended "concealed" ones.
"""

from __future__ import annotations

import math
import zlib
from dataclasses import dataclass, field

import numpy as np
from numba import njit

from idmbench.recording import Recording

FS_HZ = 20000
G = 9.81
OPTICS_N = 128
COUNT_M = 632.99135e-9 / OPTICS_N * 0.9997288
DEFAULT_DT = 0.5e-6

# Default ("concealed") magnitudes of each effect; a user dict overrides single parameters.
EFFECTS: dict[str, dict[str, float]] = {
    "bouc_wen": {"alpha": 0.35, "beta": 0.0075, "gamma": 0.0025, "gain": 0.0},
    "log_creep": {"gamma": 0.02, "t0_s": 1e-3},
    "exp_creep": {"a1": 0.015, "tau1_s": 0.01, "a2": 0.02, "tau2_s": 0.3},
    "asym_creep": {"a_up": 0.02, "tau_up_s": 0.02, "a_down": 0.07, "tau_down_s": 0.06},
    "poly_nonlinearity": {"a2": 0.19, "gain": 0.0},
    "stribeck_exp": {"mu_s": 0.39, "mu_k": None, "v_s": 1e-3},
    "tilt": {"angle_deg": 0.3},
    "asym_friction": {"mu_fwd": 0.306, "mu_bwd": 0.294},
    "viscous": {"b": 10.0},
    "cable": {"F0": 0.1, "L": 30e-6, "x0": 0.0, "hyst_N": 0.0, "hyst_k": 2e4},
    "slew": {"rate_v_per_us": 0.5},
    "amp_2nd_order": {"f_hz": 3000.0, "zeta": 0.7},
    "guide_waviness": {"a": 0.1, "lambda_m": 10e-6, "phase_rad": 0.0},
    "mass_change": {"extra_kg": 0.05},
    "floor_vibration": {"accel_m_s2": 0.3, "freq_hz": 120.0, "phase_rad": 0.0, "random_phase": 1.0},
    "detent": {"F_N": 0.01, "lambda_m": 8e-6, "phase_rad": 0.0},
    "dahl_presliding": {"sigma0": 2e6, "n": 2.0},
    "lugre_presliding": {"sigma0": 3e6, "sigma1": 300.0, "sigma2": 0.0, "fs_ratio": 1.25, "v_s": 1e-3},
}

# the characterize plan: (name, setup, wave, amp_v, freq_hz, duty, cycles, hold_s)
STANDARD_PLAN = [
    ("piezo-step-hold", "piezo", "square", 100, 3, 0.5, 1, 0),
    ("piezo-small-steps", "piezo", "square", 20, 20, 0.5, 3, 0),
    ("piezo-triangle", "piezo", "triangle", 100, 20, 0.5, 3, 0),
    ("piezo-minor-loops", "piezo", "table", None, None, None, None, 0),
    ("idm-fwd-100V-300Hz", "idm", "sawtooth", 100, 300, 0.95, 40, 0.005),
    ("idm-bwd-100V-300Hz", "idm", "sawtooth", 100, 300, 0.05, 40, 0.005),
    ("idm-fwd-45V-300Hz", "idm", "sawtooth", 45, 300, 0.95, 30, 0.005),
    ("idm-fwd-40V-100Hz", "idm", "sawtooth", 40, 100, 0.95, 12, 0.005),
    ("idm-fwd-100V-1000Hz", "idm", "sawtooth", 100, 1000, 0.95, 60, 0.005),
    ("idm-long-fwd", "idm", "sawtooth", 100, 600, 0.95, 200, 0.005),
    ("idm-long-bwd", "idm", "sawtooth", 100, 600, 0.05, 200, 0.005),
]
MINOR_LOOP_V = (0.0, 100.0, 40.0, 80.0, 20.0, 60.0, 0.0)
MINOR_LOOP_S_PER_100V = 0.020
MINOR_LOOP_TAIL_S = 0.020


@dataclass
class ForeignBench:
    """Parameters of the foreign bench (SI units); ``effects`` maps effect name -> parameters."""

    k: float = 1e7
    c: float = 200.0
    mu: float = 0.3
    d: float = 1e-7
    M: float = 0.25
    m: float = 0.05
    amp_hz: float = 1e4
    noise_m: float = 2e-9
    seed: int = 0
    effects: dict[str, dict] = field(default_factory=dict)
    dt: float = DEFAULT_DT  # integrator step, s (rounded to an integer fraction of the tick)


# ---------------------------------------------------------------------------------------------
# waveforms (own implementation)


def _volts_to_codes(v: np.ndarray) -> np.ndarray:
    """code = round(V / 100 V * 255), half to even, with ties judged on the exact value: a formula
    that should land on .5 (e.g. 90 V -> 229.5) but misses it by rounding error counts as a tie."""
    x = np.asarray(v, dtype=np.float64) / 100.0 * 255.0
    fl = np.floor(x)
    tie = np.abs(x - fl - 0.5) < 1e-9
    code = np.where(tie, fl + (fl % 2 == 1), np.floor(x + 0.5))
    return np.clip(code, 0, 255).astype(np.uint8)


def drive_codes(wave: str, amp_v: float = 0.0, freq_hz: float = 0.0, duty: float = 0.5, cycles: float = 0,
                hold_s: float = 0.0, table: np.ndarray | None = None, fs_hz: int = FS_HZ) -> np.ndarray:
    """DA codes (uint8) of one run: the driven part, then ``hold_s`` at 0 V.

    ``sawtooth``: phase = frac(i f / fs), V = A phase/duty while phase < duty, else A (1 - phase)/(1 - duty);
    ``triangle``: the sawtooth at duty 0.5; ``square``: A while phase < duty, else 0; ``hold``: A
    throughout; ``table``: the given codes. Driven ticks: round(cycles fs / f).
    """
    wave = wave.lower()
    tail = np.zeros(int(round(hold_s * fs_hz)), dtype=np.uint8)
    if wave == "table":
        if table is None:
            raise ValueError("wave 'table' needs table=codes")
        return np.concatenate([np.asarray(table, dtype=np.uint8), tail])
    if wave not in ("sawtooth", "triangle", "square", "hold"):
        raise ValueError(f"unknown wave {wave!r}")
    if not 0 <= amp_v <= 100:
        raise ValueError("amp_v must be within 0..100 V")
    n = int(round(cycles * fs_hz / freq_hz))
    i = np.arange(n, dtype=np.float64)
    if float(freq_hz).is_integer():
        phase = np.mod(np.arange(n, dtype=np.int64) * int(freq_hz), fs_hz) / fs_hz
    else:
        phase = np.mod(i * freq_hz / fs_hz, 1.0)
    if wave == "triangle":
        duty = 0.5
    if wave in ("sawtooth", "triangle"):
        v = np.where(phase < duty, amp_v * phase / duty, amp_v * (1.0 - phase) / (1.0 - duty))
    elif wave == "square":
        v = np.where(phase < duty, float(amp_v), 0.0)
    else:
        v = np.full(n, float(amp_v))
    return np.concatenate([_volts_to_codes(v), tail])


def minor_loop_codes(fs_hz: int = FS_HZ) -> np.ndarray:
    """0 -> 100 -> 40 -> 80 -> 20 -> 60 -> 0 V in ramps of 20 ms per 100 V, then 20 ms at 0 V."""
    parts = []
    for va, vb in zip(MINOR_LOOP_V[:-1], MINOR_LOOP_V[1:]):
        n = int(round(abs(vb - va) / 100.0 * MINOR_LOOP_S_PER_100V * fs_hz))
        parts.append(va + (vb - va) * np.arange(n) / n)
    parts.append(np.zeros(int(round(MINOR_LOOP_TAIL_S * fs_hz))))
    return _volts_to_codes(np.concatenate(parts))


# ---------------------------------------------------------------------------------------------
# parameter vector for the compiled core

(P_K, P_C, P_D, P_M, P_MC, P_TAU, P_AMP2, P_W, P_ZETA, P_SLEW, P_BW, P_BWA, P_BWB, P_BWG, P_A2,
 P_MSF, P_MSB, P_MKF, P_MKB, P_VS, P_B, P_FGS, P_FGC, P_N, P_CF0, P_CL, P_CX0, P_CHF, P_CHK,
 P_WA, P_WL, P_WP, P_VA, P_VW, P_VP, P_DA, P_DL, P_DP, P_PS0, P_PSN, P_LS0, P_LS1, P_LS2, P_LFS, P_LVS,
 P_NP) = range(46)


def effect_params(bench: ForeignBench) -> dict[str, dict[str, float]]:
    """The effects of ``bench`` with defaults filled in; raises ValueError on unknown names."""
    out = {}
    for name, given in (bench.effects or {}).items():
        if name not in EFFECTS:
            raise ValueError(f"unknown effect {name!r}; known: {', '.join(EFFECTS)}")
        given = dict(given or {})
        bad = set(given) - set(EFFECTS[name])
        if bad:
            raise ValueError(f"effect {name}: unknown parameter(s) {', '.join(sorted(bad))}")
        merged = {**EFFECTS[name], **given}
        if name == "stribeck_exp" and merged["mu_k"] is None:
            merged["mu_k"] = bench.mu
        out[name] = {k: float(v) for k, v in merged.items()}
    return out


def _param_vector(bench: ForeignBench, setup: str) -> np.ndarray:
    e = effect_params(bench)
    p = np.zeros(P_NP)
    p[P_K], p[P_C], p[P_D], p[P_MC] = bench.k, bench.c, bench.d, bench.m
    M = bench.M + e.get("mass_change", {}).get("extra_kg", 0.0)
    p[P_M] = M
    p[P_TAU] = 1.0 / (2 * math.pi * bench.amp_hz)
    if "amp_2nd_order" in e:
        p[P_AMP2] = 1.0
        p[P_W] = 2 * math.pi * e["amp_2nd_order"]["f_hz"]
        p[P_ZETA] = e["amp_2nd_order"]["zeta"]
    if "slew" in e:
        p[P_SLEW] = e["slew"]["rate_v_per_us"] * 1e6
    if "bouc_wen" in e:
        p[P_BW] = 1.0
        bw = e["bouc_wen"]
        p[P_BWA], p[P_BWB], p[P_BWG] = bw["alpha"], bw["beta"], bw["gamma"]
        gain = bw["gain"]
        if gain <= 0.0:  # auto: the virgin 0 -> 100 V rise keeps its nominal d * 100 V
            sb = bw["beta"] + bw["gamma"]
            h100 = bw["alpha"] * 100.0 if sb <= 0 else bw["alpha"] / sb * (1.0 - math.exp(-sb * 100.0))
            gain = 100.0 / (100.0 - h100)
        p[P_D] *= gain
    if "poly_nonlinearity" in e:
        a2 = e["poly_nonlinearity"]["a2"]
        p[P_A2] = a2
        gain = e["poly_nonlinearity"]["gain"]
        p[P_D] *= gain if gain > 0.0 else 1.0 / (1.0 + a2)  # auto: 100 V still gives d 100 V
    mkf = mkb = bench.mu
    ratio = 1.0
    if "stribeck_exp" in e:
        s = e["stribeck_exp"]
        mkf = mkb = s["mu_k"]
        ratio = s["mu_s"] / s["mu_k"]
        p[P_VS] = s["v_s"]
    if "asym_friction" in e:
        mkf, mkb = e["asym_friction"]["mu_fwd"], e["asym_friction"]["mu_bwd"]
    p[P_MKF], p[P_MKB] = mkf, mkb
    p[P_MSF], p[P_MSB] = mkf * ratio, mkb * ratio
    p[P_B] = e.get("viscous", {}).get("b", 0.0)
    a = math.radians(e.get("tilt", {}).get("angle_deg", 0.0)) if setup == "idm" else 0.0
    p[P_FGS] = M * G * math.sin(a)
    p[P_FGC] = bench.m * G * math.sin(a)
    p[P_N] = (M + bench.m) * G * math.cos(a)
    if "cable" in e:
        cb = e["cable"]
        p[P_CF0], p[P_CL], p[P_CX0], p[P_CHF], p[P_CHK] = cb["F0"], cb["L"], cb["x0"], cb["hyst_N"], cb["hyst_k"]
    if "guide_waviness" in e:
        w = e["guide_waviness"]
        p[P_WA], p[P_WL], p[P_WP] = w["a"], w["lambda_m"], w["phase_rad"]
    if "floor_vibration" in e:
        fv = e["floor_vibration"]
        p[P_VA], p[P_VW], p[P_VP] = fv["accel_m_s2"], 2 * math.pi * fv["freq_hz"], fv["phase_rad"]
    if "detent" in e:
        dt_ = e["detent"]
        p[P_DA], p[P_DL], p[P_DP] = dt_["F_N"], dt_["lambda_m"], dt_["phase_rad"]
    if "dahl_presliding" in e:
        ps = e["dahl_presliding"]
        if ps["sigma0"] <= 0.0 or ps["n"] < 1.0:
            raise ValueError("dahl_presliding: sigma0 must be > 0 and n >= 1")
        p[P_PS0], p[P_PSN] = ps["sigma0"], ps["n"]
    if "lugre_presliding" in e:
        lg = e["lugre_presliding"]
        if "dahl_presliding" in e:
            raise ValueError("lugre_presliding and dahl_presliding are two laws of the same contact: choose one")
        if lg["sigma0"] <= 0.0 or lg["sigma1"] < 0.0 or lg["sigma2"] < 0.0 or lg["fs_ratio"] < 1.0 or lg["v_s"] <= 0.0:
            raise ValueError("lugre_presliding: sigma0 and v_s must be > 0, sigma1 and sigma2 >= 0, fs_ratio >= 1")
        p[P_LS0], p[P_LS1], p[P_LS2], p[P_LFS], p[P_LVS] = (lg["sigma0"], lg["sigma1"], lg["sigma2"], lg["fs_ratio"],
                                                            lg["v_s"])
    return p


def _creep_table(bench: ForeignBench, codes: np.ndarray, fs_hz: int = FS_HZ) -> np.ndarray:
    """Creep extension at the tick instants 0..N (m): gamma d sum_j dV_j log10(1 + (t - t_j)/t0)."""
    n = len(codes)
    e = effect_params(bench)
    if n == 0 or not {"log_creep", "exp_creep", "asym_creep"} & set(e):
        return np.zeros(n + 1)
    from scipy.signal import fftconvolve

    u = codes.astype(np.float64) * 100.0 / 255.0
    dv = np.diff(u, prepend=0.0)  # change at the start of tick j
    t = np.arange(n + 1) / fs_hz
    out = np.zeros(n + 1)
    if "log_creep" in e:
        gam, t0 = e["log_creep"]["gamma"], e["log_creep"]["t0_s"]
        out += gam * fftconvolve(dv, np.log10(1.0 + t / t0))[: n + 1]
    if "exp_creep" in e:
        c = e["exp_creep"]
        kern = c["a1"] * -np.expm1(-t / c["tau1_s"]) + c["a2"] * -np.expm1(-t / c["tau2_s"])
        out += fftconvolve(dv, kern)[: n + 1]
    if "asym_creep" in e:
        c = e["asym_creep"]
        out += c["a_up"] * fftconvolve(np.maximum(dv, 0.0), -np.expm1(-t / c["tau_up_s"]))[: n + 1]
        out += c["a_down"] * fftconvolve(np.minimum(dv, 0.0), -np.expm1(-t / c["tau_down_s"]))[: n + 1]
    return bench.d * out


# ---------------------------------------------------------------------------------------------
# compiled core


@njit(cache=True)
def _drive_rates(y, u, p):
    """Amplifier and Bouc-Wen rates: (dVa/dt, d2Va/dt2, dh/dt)."""
    va = y[4]
    if p[P_AMP2] > 0.0:
        w = p[P_W]
        dva = y[5]
        dvad = w * w * (u - va) - 2.0 * p[P_ZETA] * w * y[5]
    else:
        dva = (u - va) / p[P_TAU]
        dvad = 0.0
        s = p[P_SLEW]
        if s > 0.0:
            if dva > s:
                dva = s
            elif dva < -s:
                dva = -s
    dh = 0.0
    if p[P_BW] > 0.0:
        h = y[6]
        dh = p[P_BWA] * dva - p[P_BWB] * abs(dva) * h - p[P_BWG] * dva * abs(h)
    return dva, dvad, dh


@njit(cache=True)
def _piezo_force(y, u, crl, crr, p):
    """Force of the piezo element on the slider, and the drive rates."""
    dva, dvad, dh = _drive_rates(y, u, p)
    va = y[4]
    a2 = p[P_A2]
    lv = va + a2 * va * va / 100.0
    dlv = dva * (1.0 + 2.0 * a2 * va / 100.0)
    ext = p[P_D] * (lv - y[6]) + crl
    extd = p[P_D] * (dlv - dh) + crr
    fp = p[P_K] * (y[2] - y[0] - ext) + p[P_C] * (y[3] - y[1] - extd)
    return fp, dva, dvad, dh


@njit(cache=True)
def _other_force(y, p):
    """Forces on the slider other than the piezo and friction: gravity along the guide, cable."""
    f = -p[P_FGS] - y[7]
    if p[P_CF0] != 0.0:
        f -= p[P_CF0] * math.tanh((y[0] - p[P_CX0]) / p[P_CL])
    if p[P_DA] != 0.0:
        f -= p[P_DA] * math.sin(2.0 * math.pi * y[0] / p[P_DL] + p[P_DP])
    return f


@njit(cache=True)
def _waviness(x, p):
    if p[P_WA] != 0.0:
        return 1.0 + p[P_WA] * math.sin(2.0 * math.pi * x / p[P_WL] + p[P_WP])
    return 1.0


@njit(cache=True)
def _rhs(y, mode, u, crl, crr, p, dy):
    fp, dva, dvad, dh = _piezo_force(y, u, crl, crr, p)
    dy[2] = y[3]
    dy[3] = (-fp - p[P_FGC]) / p[P_MC]
    dy[4] = dva
    dy[5] = dvad
    dy[6] = dh
    if mode == 2:
        # pre-sliding: no stuck mode; Dahl: the friction force is the state y[8]; LuGre: the
        # bristle deflection is (friction sigma0 z + sigma1 z' + sigma2 v)
        v = y[1]
        sg = 1.0 if v > 0.0 else (-1.0 if v < 0.0 else 0.0)
        fc = (p[P_MKF] if v >= 0.0 else p[P_MKB]) * _waviness(y[0], p) * p[P_N]
        if p[P_LS0] > 0.0:
            q = v / p[P_LVS]
            gv = fc * (1.0 + (p[P_LFS] - 1.0) * math.exp(-q * q))
            zd = v - p[P_LS0] * abs(v) * y[8] / gv
            dy[8] = zd
            ff = p[P_LS0] * y[8] + p[P_LS1] * zd + p[P_LS2] * v
        else:
            r = 1.0 - y[8] / fc * sg
            phi = abs(r) ** p[P_PSN] * (1.0 if r >= 0.0 else -1.0)
            dy[8] = p[P_PS0] * v * phi
            ff = y[8]
        dy[0] = v
        dy[1] = (fp - ff - p[P_B] * v + _other_force(y, p)) / p[P_M]
        dy[7] = p[P_CHK] * v * (1.0 - y[7] / p[P_CHF] * sg) if p[P_CHF] > 0.0 else 0.0
        return
    dy[8] = 0.0
    if mode == 0:
        dy[0] = 0.0
        dy[1] = 0.0
        dy[7] = 0.0
        return
    v = y[1]
    if mode > 0:
        mk = p[P_MKF]
        ms = p[P_MSF]
    else:
        mk = p[P_MKB]
        ms = p[P_MSB]
    mu = mk
    if p[P_VS] > 0.0:
        r = v / p[P_VS]
        mu = mk + (ms - mk) * math.exp(-r * r)
    mu *= _waviness(y[0], p)
    f = fp - mode * mu * p[P_N] - p[P_B] * v + _other_force(y, p)
    dy[0] = v
    dy[1] = f / p[P_M]
    if p[P_CHF] > 0.0:
        dy[7] = p[P_CHK] * v * (1.0 - y[7] / p[P_CHF] * mode)
    else:
        dy[7] = 0.0


@njit(cache=True)
def _rk4(y, mode, dt, t, u, c0, cs, p, out, w):
    """One RK4 step of length dt from tick-local time t; result in out. w: (5, n) scratch."""
    n = y.shape[0]
    k1, k2, k3, k4, yt = w[0], w[1], w[2], w[3], w[4]
    _rhs(y, mode, u, c0 + cs * t, cs, p, k1)
    for i in range(n):
        yt[i] = y[i] + 0.5 * dt * k1[i]
    _rhs(yt, mode, u, c0 + cs * (t + 0.5 * dt), cs, p, k2)
    for i in range(n):
        yt[i] = y[i] + 0.5 * dt * k2[i]
    _rhs(yt, mode, u, c0 + cs * (t + 0.5 * dt), cs, p, k3)
    for i in range(n):
        yt[i] = y[i] + dt * k3[i]
    _rhs(yt, mode, u, c0 + cs * (t + dt), cs, p, k4)
    for i in range(n):
        out[i] = y[i] + dt / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])


@njit(cache=True)
def _applied(y, t, u, c0, cs, p):
    """Net non-friction force on the slider held at rest (v1 = 0 in y)."""
    fp, _, _, _ = _piezo_force(y, u, c0 + cs * t, cs, p)
    return fp + _other_force(y, p)


@njit(cache=True)
def _excess(y, t, u, c0, cs, p):
    """How far the applied force exceeds static friction (> 0: the slider breaks away)."""
    f = _applied(y, t, u, c0, cs, p)
    wv = _waviness(y[0], p)
    gp = f - p[P_MSF] * wv * p[P_N]
    gm = -f - p[P_MSB] * wv * p[P_N]
    return gp if gp > gm else gm


@njit(cache=True)
def _decide(y, t, u, c0, cs, p):
    """Mode of a slider at rest: 0 stick, +1/-1 slide."""
    f = _applied(y, t, u, c0, cs, p)
    wv = _waviness(y[0], p)
    if f > p[P_MSF] * wv * p[P_N]:
        return 1
    if -f > p[P_MSB] * wv * p[P_N]:
        return -1
    return 0


@njit(cache=True)
def _advance(y, mode, dt, t, u, c0, cs, p, clamped, ynew, ytry, w):
    """Advance y (in place) by dt from tick-local time t, switching modes inside the step."""
    remaining = dt
    it = 0
    events = 0
    while remaining > 1e-15:
        it += 1
        _rk4(y, mode, remaining, t, u, c0, cs, p, ynew, w)
        if mode == 2:  # pre-sliding friction: one smooth mode, nothing to locate
            y[:] = ynew
            break
        if clamped or it > 24:
            if mode != 0 and mode * ynew[1] < 0.0:
                ynew[1] = 0.0
            y[:] = ynew
            break
        if mode == 0:
            g1 = _excess(ynew, t + remaining, u, c0, cs, p)
            if g1 <= 0.0:
                y[:] = ynew
                break
            g0 = _excess(y, t, u, c0, cs, p)
            if g0 > 0.0:
                mode = _decide(y, t, u, c0, cs, p)
                if mode == 0:
                    mode = 1 if _applied(ynew, t + remaining, u, c0, cs, p) > 0.0 else -1
                continue
            # Illinois regula falsi on the fraction th of the remaining step: g(a) <= 0 < g(b)
            a, ga, b, gb = 0.0, g0, 1.0, g1
            side = 0
            for _ in range(30):
                th = a - ga * (b - a) / (gb - ga)
                if not (a < th < b):
                    th = 0.5 * (a + b)
                _rk4(y, 0, th * remaining, t, u, c0, cs, p, ytry, w)
                gt = _excess(ytry, t + th * remaining, u, c0, cs, p)
                if gt > 0.0:
                    b, gb = th, gt
                    if side == 1:
                        ga *= 0.5
                    side = 1
                else:
                    a, ga = th, gt
                    if side == -1:
                        gb *= 0.5
                    side = -1
                if (b - a) * remaining < 1e-13:
                    break
            _rk4(y, 0, b * remaining, t, u, c0, cs, p, ytry, w)
            y[:] = ytry
            t += b * remaining
            remaining -= b * remaining
            f = _applied(y, t, u, c0, cs, p)
            mode = 1 if f > 0.0 else -1
            events += 1
            continue
        s = mode
        f1 = s * ynew[1]
        if f1 > 0.0:
            y[:] = ynew
            break
        f0 = s * y[1]
        if f0 <= 0.0:
            # a slide that cannot start (the force fell back inside the static band): stick
            y[1] = 0.0
            mode = 0
            continue
        a, fa, b, fb = 0.0, f0, 1.0, f1
        side = 0
        for _ in range(30):
            th = a - fa * (b - a) / (fb - fa)
            if not (a < th < b):
                th = 0.5 * (a + b)
            _rk4(y, s, th * remaining, t, u, c0, cs, p, ytry, w)
            ft = s * ytry[1]
            if ft > 0.0:
                a, fa = th, ft
                if side == 1:
                    fb *= 0.5
                side = 1
            else:
                b, fb = th, ft
                if side == -1:
                    fa *= 0.5
                side = -1
            if (b - a) * remaining < 1e-13:
                break
        _rk4(y, s, b * remaining, t, u, c0, cs, p, ytry, w)
        y[:] = ytry
        y[1] = 0.0
        t += b * remaining
        remaining -= b * remaining
        mode = _decide(y, t, u, c0, cs, p)
        events += 1
    return mode, events


@njit(cache=True)
def _simulate(volts, creep, p, nsub, tick, y0, clamped):
    n = volts.shape[0]
    x1 = np.empty(n)
    x2 = np.empty(n)
    y = y0.copy()
    ynew = np.empty_like(y)
    ytry = np.empty_like(y)
    w = np.empty((5, y.shape[0]))
    h = tick / nsub
    mode = 2 if (p[P_PS0] > 0.0 or p[P_LS0] > 0.0) and not clamped else 0
    events = 0
    fgs, fgc = p[P_FGS], p[P_FGC]
    for i in range(n):
        x1[i] = y[0]
        x2[i] = y[2]
        u = volts[i]
        c0 = creep[i]
        cs = (creep[i + 1] - creep[i]) / tick
        if mode == 0 and not clamped:
            # the drive rate (hence the damper force) jumps at a tick boundary: re-decide at once
            mode = _decide(y, 0.0, u, c0, cs, p)
        for k in range(nsub):
            if p[P_VA] != 0.0:
                # the floor's acceleration acts on both masses like gravity along the guide; held
                # over each 0.5 us sub-step at its mid-point value
                a = p[P_VA] * math.sin(p[P_VW] * (i * tick + (k + 0.5) * h) + p[P_VP])
                p[P_FGS] = fgs + p[P_M] * a
                p[P_FGC] = fgc + p[P_MC] * a
            mode, ev = _advance(y, mode, h, k * h, u, c0, cs, p, clamped, ynew, ytry, w)
            events += ev
    return x1, x2, events


# ---------------------------------------------------------------------------------------------
# public API


def simulate(bench: ForeignBench, setup: str, codes: np.ndarray, dt: float | None = None) -> dict:
    """Noise-free simulation: true x1, x2 at each tick instant t_i (before tick i's drive).

    Returns ``{"x": measured body (x1 for idm, x2 for piezo), "x1", "x2", "events"}``.
    """
    setup = setup.lower()
    if setup not in ("idm", "piezo"):
        raise ValueError(f"setup must be 'idm' or 'piezo', not {setup!r}")
    codes = np.asarray(codes, dtype=np.uint8)
    tick = 1.0 / FS_HZ
    nsub = max(1, int(round(tick / (dt or bench.dt))))
    p = _param_vector(bench, setup)
    if p[P_VA] != 0.0 and effect_params(bench)["floor_vibration"]["random_phase"]:
        p[P_VP] += 2 * math.pi * (zlib.crc32(b"vib" + setup.encode() + codes.tobytes()) % 10007) / 10007
    creep = _creep_table(bench, codes)
    y0 = np.zeros(9)
    y0[2] = -p[P_FGC] / p[P_K]  # counter-mass at rest on its spring (tilt)
    volts = codes.astype(np.float64) * 100.0 / 255.0
    x1, x2, events = _simulate(volts, creep, p, nsub, tick, y0, setup == "piezo")
    return {"x": x2 if setup == "piezo" else x1, "x1": x1, "x2": x2, "events": int(events)}


def measure(bench: ForeignBench, x: np.ndarray, salt: bytes = b"") -> np.ndarray:
    """Sensor: seeded Gaussian noise, then rounding to interferometer counts."""
    rng = np.random.default_rng([int(bench.seed), zlib.crc32(salt)])
    noisy = x + (rng.standard_normal(len(x)) * bench.noise_m if bench.noise_m > 0 else 0.0)
    return np.rint(noisy / COUNT_M) * COUNT_M + 0.0  # + 0.0: no negative zeros


def record(bench: ForeignBench, setup: str, codes: np.ndarray, meta: dict | None = None) -> Recording:
    """Simulate one run and return it as a Recording (columns t_s, drive_v, x_m only)."""
    codes = np.asarray(codes, dtype=np.uint8)
    meta = dict(meta or {})
    name = str(meta.pop("name", ""))
    sim = simulate(bench, setup, codes)
    x_m = measure(bench, sim["x"], setup.encode() + codes.tobytes())
    head = {"setup": setup.lower(), "fs_hz": FS_HZ, "optics_n": OPTICS_N}
    head.update(meta)
    head.setdefault("source", "foreign_sim")
    n = len(codes)
    return Recording(meta={k: str(v) for k, v in head.items()}, t_s=np.arange(n) / FS_HZ,
                     drive_v=codes.astype(np.float64) * 100.0 / 255.0, x_m=x_m, name=name)


def plan_codes(entry) -> tuple[np.ndarray, dict]:
    """Codes and metadata of one STANDARD_PLAN entry."""
    name, setup, wave, amp, freq, duty, cycles, hold = entry
    if wave == "table":
        codes = drive_codes("table", table=minor_loop_codes(), hold_s=hold)
        meta = {"wave": "table", "table_ticks": len(codes), "hold_s": hold}
    else:
        codes = drive_codes(wave, amp, freq, duty, cycles, hold)
        meta = {"wave": wave, "amp_v": float(amp), "freq_hz": float(freq), "duty": float(duty),
                "cycles": cycles, "hold_s": float(hold)}
    return codes, meta


def standard_set(bench: ForeignBench) -> list[Recording]:
    """The characterize plan's experiments, simulated on ``bench``."""
    recs = []
    for entry in STANDARD_PLAN:
        codes, meta = plan_codes(entry)
        recs.append(record(bench, entry[1], codes, {"name": entry[0], **meta}))
    return recs


def cycle_steps(x: np.ndarray, freq_hz: float, cycles: int, at_phase: float = 0.9, fs_hz: int = FS_HZ) -> np.ndarray:
    """Per-cycle displacement: x sampled at the same phase (default 0.9, slider at rest) of each cycle, differenced."""
    period = fs_hz / freq_hz
    marks = np.array([int(math.ceil(j * period + at_phase * period - 1e-9)) for j in range(cycles)])
    return np.diff(np.asarray(x)[np.minimum(marks, len(x) - 1)])


# the set a new user tried in issue 12 (10 recordings): forward and backward sawtooths at 100 V and
# 60 V, 300 Hz and 1 kHz, a long forward-then-back travel, a piezo-rig step and two triangles
USER_PLAN = [
    ("rig-step", "piezo", "square", 100, 4, 0.5, 1, 0),
    ("rig-triangle-100V", "piezo", "triangle", 100, 20, 0.5, 3, 0),
    ("rig-triangle-50V", "piezo", "triangle", 50, 40, 0.5, 4, 0),
    ("fwd-100V-300Hz", "idm", "sawtooth", 100, 300, 0.95, 40, 0.005),
    ("bwd-100V-300Hz", "idm", "sawtooth", 100, 300, 0.05, 40, 0.005),
    ("fwd-60V-300Hz", "idm", "sawtooth", 60, 300, 0.95, 40, 0.005),
    ("bwd-60V-300Hz", "idm", "sawtooth", 60, 300, 0.05, 40, 0.005),
    ("fwd-100V-1000Hz", "idm", "sawtooth", 100, 1000, 0.95, 80, 0.005),
    ("bwd-100V-1000Hz", "idm", "sawtooth", 100, 1000, 0.05, 80, 0.005),
    ("long-fwd-then-bwd", "idm", "fwdbwd", 100, 600, 0.95, 150, 0.005),
]


def user_plan_codes() -> list[tuple[str, str, np.ndarray, dict]]:
    """(name, setup, DA codes, metadata) of each USER_PLAN run (the long run: ``cycles``
    forward, then as many backward)."""
    out = []
    for name, setup, wave, amp, freq, duty, cycles, hold in USER_PLAN:
        if wave == "fwdbwd":
            codes = np.concatenate([drive_codes("sawtooth", amp, freq, duty, cycles, 0.0),
                                    drive_codes("sawtooth", amp, freq, 1.0 - duty, cycles, hold)])
            meta = {"wave": "table", "hold_s": float(hold)}
        else:
            codes = drive_codes(wave, amp, freq, duty, cycles, hold)
            meta = {"wave": wave, "amp_v": float(amp), "freq_hz": float(freq), "duty": float(duty),
                    "cycles": cycles, "hold_s": float(hold)}
        out.append((name, setup, codes, meta))
    return out


def user_set(bench: ForeignBench) -> list[Recording]:
    """USER_PLAN simulated on ``bench`` (:func:`user_plan_codes`)."""
    return [record(bench, setup, codes, {"name": name, **meta}) for name, setup, codes, meta in user_plan_codes()]
