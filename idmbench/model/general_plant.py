"""1-D IDM / piezo-rig simulator for general slider force laws (fixed-step RK4, in-step switches).

The exact engine (:mod:`idmbench.model.plant`) holds only laws that keep every mode linear
(Coulomb friction with a static/kinetic split, constant, viscous and linear-spring forces).
This one holds nonlinear terms inside a mode: friction that decays with slip speed (Stribeck
curve, exponential or Gaussian), pre-sliding friction (LuGre, Dahl), a saturating cable with a
Dahl hysteresis, forces along a dictionary of bases (the terms a discovered force is made of),
and an amplifier of second order or with a slew limit of its output rate. It is used only by
the candidates whose form needs it; it is several times slower than the exact engine.

Model (SI units), as :mod:`idmbench.model.plant`: slider x1, v1 (mass M), counter-mass x2, v2
(mass m), piezo spring k and damper c between them, extension l = d Va of the amplifier output
Va, ``Fp = k (x2 - x1 - l) + c (v2 - v1 - ldot)`` on the slider, ``-Fp`` on the counter-mass,
normal force N = (M + m) g. On the slider besides Fp: the friction law, ``SliderForces``
(through :func:`terms_from_forces`) and every :class:`ForceTerm`.

* Friction (:class:`FrictionLaw`), mu_k = params.mu (per direction from ``forces``), mu_s the
  breakaway coefficient: ``coulomb`` kinetic mu_k while sliding (breakaway at mu_s);
  ``stribeck_exp`` / ``stribeck_gauss`` mu(v) = mu_k + (mu_s - mu_k) exp(-(|v| / v_s)^delta),
  delta 1 / 2, breakaway at mu_s; ``lugre`` F = sigma0 z + sigma1 z' + sigma2 v,
  z' = v - sigma0 |v| z / g(v), g(v) = mu(v) N (the Gaussian Stribeck curve); ``dahl`` the same
  with g = mu_k N (no Stribeck decay) and sigma1 as given, or with Dahl's exponent n
  (``dahl_exponent``): z' = v |1 - sigma0 z sgn(v) / g|^n sgn(1 - sigma0 z sgn(v) / g). The first three have true sticking;
  LuGre and Dahl have no stuck mode (pre-sliding is the bristle deflection z). ``sigma2`` is a
  viscous term in every kind.
* Piezo (:class:`PiezoLaw`): the free extension is d (g(Va) - h), g the amplifier output bent by
  a single-valued cubic through 0 V and ``v_ref`` (a bow and a skew of the chord), h a Bouc-Wen
  hysteresis driven by Va, both evaluated on the amplifier output itself (with their rates,
  g'(Va) Va' - h', in the piezo damper).
* Amplifier (:class:`AmplifierLaw`): first order with corner params.amp_cutoff_hz, optionally
  with its output rate limited to +-slew_v_per_s (continuous: dVa/dt = clip((Vc - Va) / tau));
  or second order (f_hz, zeta). Solved in closed form within each tick (Vc is held).

Numerics: ``substeps`` classical RK4 steps per tick on ``[x1, v1, x2 - x1, v2, z, fh]`` with
explicit stuck / sliding modes; a switch (stop: v1 changes sign; breakaway: the force friction
must cancel leaves the static band mu_s N) is located inside the step by regula falsi on the
step length (to 1e-13 s), v1 set to 0 at a stop, the rest of the step done in the new mode.
Convergence in ``substeps``: ``benchmarks/general_plant_convergence.py``; agreement with the
exact engine where the law is Coulomb: tests/test_general_plant.py.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Sequence

import numpy as np

from idmbench.model.constants import FS_HZ
from idmbench.model.params import SETUPS, PlantParams
from idmbench.model.plant import SliderForces

__all__ = ["FrictionLaw", "ForceTerm", "AmplifierLaw", "PiezoLaw", "GeneralPlant", "simulate_general",
           "terms_from_forces", "FRICTION_KINDS", "TERM_KINDS"]

FRICTION_KINDS = ("coulomb", "stribeck_exp", "stribeck_gauss", "dahl", "lugre")
TERM_KINDS = ("const", "x", "v", "v_abs_v", "sign_v", "sin_x", "cos_x", "sin_t", "cos_t", "drive",
              "drive_rate", "t", "tanh_x", "mu_sin_x", "mu_cos_x", "dahl")
"""Same order as the kernel's T_* codes (idmbench.model._general_kernel)."""
V_SLIP_MAX = 0.2
"""Slip speed up to which a LuGre / Dahl bristle state stays within RK4's stability, m/s
(the IDM's fast edges at 100 V slip at < 0.1 m/s)."""
FREE_SUBSTEPS = 32
"""Least RK4 steps per tick with LuGre / Dahl friction: the bristle rate has a kink at every
reversal of the slider (|v|), which the steps do not locate (a Dahl slider, 1 kHz sawtooth,
largest error against 512 steps: 1.9 nm at 8 steps, 0.15 at 16, 0.09 at 32)."""
_SCALED = {"sin_x", "cos_x", "sin_t", "cos_t", "tanh_x", "mu_sin_x", "mu_cos_x", "dahl"}


def _number(name: str, v, *, positive: bool = False, nonneg: bool = False) -> None:
    if not isinstance(v, (int, float)) or isinstance(v, bool) or not math.isfinite(v):
        raise ValueError(f"{name} must be a finite number, got {v!r}")
    if positive and v <= 0:
        raise ValueError(f"{name} must be > 0, got {v!r}")
    if nonneg and v < 0:
        raise ValueError(f"{name} must be >= 0, got {v!r}")


@dataclass(frozen=True)
class FrictionLaw:
    """Friction of the slider on the guide (see the module docstring for each ``kind``).

    Attributes
    ----------
    kind : "coulomb" | "stribeck_exp" | "stribeck_gauss" | "dahl" | "lugre"
    mu_s : breakaway (static) coefficient, -; None -> the kinetic mu (params.mu or ``forces``);
        with direction-dependent kinetic values it scales each side by mu_s / params.mu
    v_s_m_s : Stribeck velocity, m/s
    sigma0_n_per_m : bristle stiffness (lugre, dahl), N/m
    sigma1_n_s_per_m : bristle damping (lugre, dahl), N s/m
    sigma2_n_s_per_m : viscous friction (every kind), N s/m
    dahl_exponent : Dahl's exponent n (dahl only; 1 the classic model), -
    """

    kind: str = "coulomb"
    mu_s: float | None = None
    v_s_m_s: float = 1e-3
    sigma0_n_per_m: float = 0.0
    sigma1_n_s_per_m: float = 0.0
    sigma2_n_s_per_m: float = 0.0
    dahl_exponent: float = 1.0

    def __post_init__(self) -> None:
        if self.kind not in FRICTION_KINDS:
            raise ValueError(f"friction.kind must be one of {FRICTION_KINDS}, got {self.kind!r}")
        if self.mu_s is not None:
            _number("friction.mu_s", self.mu_s, nonneg=True)
        _number("friction.v_s_m_s", self.v_s_m_s, positive=True)
        for name in ("sigma0_n_per_m", "sigma1_n_s_per_m", "sigma2_n_s_per_m"):
            _number(f"friction.{name}", getattr(self, name), nonneg=True)
        if self.kind in ("dahl", "lugre") and self.sigma0_n_per_m <= 0:
            raise ValueError(f"friction.sigma0_n_per_m must be > 0 for {self.kind}")
        _number("friction.dahl_exponent", self.dahl_exponent)
        if not 1.0 <= self.dahl_exponent <= 8.0 or (self.kind != "dahl" and self.dahl_exponent != 1.0):
            raise ValueError(f"friction.dahl_exponent must be within 1..8 and is for kind dahl only, "
                             f"got {self.dahl_exponent!r}")


@dataclass(frozen=True)
class ForceTerm:
    """An extra force on the slider, N: ``coef * basis``.

    Bases by ``kind``: "const" 1; "x" x1 - x0_m (m); "v" v1 (m/s); "v_abs_v" v1 |v1|; "sign_v"
    sign(v1); "sin_x" / "cos_x" sin / cos(2 pi (x1 - x0_m) / scale), scale a wavelength (m);
    "sin_t" / "cos_t" sin / cos(2 pi t scale), scale in Hz; "drive" the amplifier output Va (V);
    "drive_rate" its rate (V/s); "t" time (s); "tanh_x" tanh((x1 - x0_m) / scale), scale in m;
    "mu_sin_x" / "mu_cos_x" not a force: the friction coefficient is multiplied by
    1 + coef sin / cos(2 pi (x1 - x0_m) / scale); "dahl" a Dahl element -Fh with
    dFh/dt = scale v1 (1 - Fh / coef sgn v1) (coef its saturation force, N; scale its
    stiffness, N/m; at most one). ``x0_m`` shifts the position bases (default 0).
    """

    kind: str
    coef: float
    scale: float = 0.0
    x0_m: float = 0.0

    def __post_init__(self) -> None:
        if self.kind not in TERM_KINDS:
            raise ValueError(f"term.kind must be one of {TERM_KINDS}, got {self.kind!r}")
        _number(f"term {self.kind}: coef", self.coef)
        _number(f"term {self.kind}: scale", self.scale)
        _number(f"term {self.kind}: x0_m", self.x0_m)
        if self.kind in _SCALED and self.scale <= 0 and self.kind not in ("sin_t", "cos_t"):
            raise ValueError(f"term {self.kind}: scale must be > 0, got {self.scale!r}")
        if self.kind == "dahl" and self.coef <= 0:
            raise ValueError(f"term dahl: coef (saturation force, N) must be > 0, got {self.coef!r}")


@dataclass(frozen=True)
class AmplifierLaw:
    """The amplifier between the DA and the piezo.

    order 1: corner params.amp_cutoff_hz (``f_hz`` ignored); slew_v_per_s > 0 limits the output
    rate continuously (0: no limit). order 2: w^2 / (s^2 + 2 zeta w s + w^2), w = 2 pi f_hz
    (no slew limit).
    """

    order: int = 1
    f_hz: float = 10_000.0
    zeta: float = 0.7
    slew_v_per_s: float = 0.0

    def __post_init__(self) -> None:
        if self.order not in (1, 2):
            raise ValueError(f"amplifier.order must be 1 or 2, got {self.order!r}")
        _number("amplifier.f_hz", self.f_hz, positive=True)
        _number("amplifier.zeta", self.zeta, positive=True)
        _number("amplifier.slew_v_per_s", self.slew_v_per_s, nonneg=True)
        if self.order == 2 and self.slew_v_per_s > 0:
            raise ValueError("amplifier: a slew limit is modelled on the first-order amplifier only")


@dataclass(frozen=True)
class PiezoLaw:
    """The piezo on the amplifier output Va: the free extension is d (g(Va) - h), V.

    Single-valued nonlinearity g(Va) = Va + 4 s (1 - s) (bow + skew (2 s - 1)) v_ref, s = Va / v_ref.
    Zero at 0 V and at v_ref, so d stays the slope of the chord; ``bow`` is the deviation at
    v_ref / 2 as a fraction of the stroke d v_ref, ``skew`` its antisymmetric (cubic) part. Every
    cubic through 0 V is this form times a gain, which d absorbs (a constant offset is the laser zero).

    Hysteresis h (V), Bouc-Wen driven by Va: dh/dt = bw_alpha Va' - bw_beta |Va'| h - bw_gamma Va' |h|
    (bw_beta, bw_gamma in 1/V; all 0: none). First-order amplifier only (its output is monotonic
    within a tick, where h is solved exactly in Va)."""

    bow: float = 0.0
    skew: float = 0.0
    v_ref: float = 100.0
    bw_alpha: float = 0.0
    bw_beta: float = 0.0
    bw_gamma: float = 0.0

    @property
    def hysteretic(self) -> bool:
        return bool(self.bw_alpha or self.bw_beta or self.bw_gamma)

    def __post_init__(self) -> None:
        _number("piezo.bow", self.bow)
        _number("piezo.skew", self.skew)
        _number("piezo.v_ref", self.v_ref, positive=True)
        for name in ("bw_alpha", "bw_beta", "bw_gamma"):
            _number(f"piezo.{name}", getattr(self, name))
        if not 0.0 <= self.bw_alpha < 1.0 or self.bw_beta + abs(self.bw_gamma) > 1.0:
            raise ValueError(f"piezo: bw_alpha must be within [0, 1) and bw_beta + |bw_gamma| at most 1 / V, "
                             f"got {self.bw_alpha:g}, {self.bw_beta:g}, {self.bw_gamma:g}")
        # then the slope g'(Va) = 1 + 4 u bow + 2 skew - 6 skew u^2 (u = 1 - 2 s) stays > 0 on 0..v_ref
        if abs(self.bow) + abs(self.skew) >= 0.25:
            raise ValueError(f"piezo: |bow| + |skew| must stay below 0.25 (a monotonic extension), "
                             f"got {self.bow:g}, {self.skew:g}")


def terms_from_forces(forces: SliderForces) -> list[ForceTerm]:
    """The force terms of a SliderForces (constant, viscous, linear cable spring)."""
    out = []
    if forces.f_ext_n:
        out.append(ForceTerm("const", float(forces.f_ext_n)))
    if forces.viscous_n_s_per_m:
        out.append(ForceTerm("v", -float(forces.viscous_n_s_per_m)))
    if forces.cable_n_per_m:
        out.append(ForceTerm("x", -float(forces.cable_n_per_m), x0_m=float(forces.cable_x0_m)))
    return out


class GeneralPlant:
    """Stateful general plant advanced tick by tick; same conventions as :class:`Plant`.

    Parameters: ``params``, ``setup`` ("idm" | "piezo"), ``friction`` (None: Coulomb),
    ``terms`` (extra forces), ``forces`` (the friction split per direction and the forces of
    a SliderForces), ``amplifier`` (None: first order at params.amp_cutoff_hz), ``fs_hz``
    (tick rate), ``substeps`` (RK4 steps per tick, >= 1), ``piezo`` (None: linear, l = d Va).
    """

    def __init__(self, params: PlantParams, setup: str = "idm", *, friction: FrictionLaw | None = None,
                 terms: Sequence[ForceTerm] = (), forces: SliderForces | None = None,
                 amplifier: AmplifierLaw | None = None, fs_hz: float = float(FS_HZ),
                 substeps: int = 16, piezo: PiezoLaw | None = None) -> None:
        from idmbench.model import _general_kernel as _g

        if not isinstance(params, PlantParams):
            raise ValueError(f"params must be a PlantParams, got {type(params).__name__}")
        if setup not in SETUPS:
            raise ValueError(f"setup must be one of {SETUPS}, got {setup!r}")
        friction = FrictionLaw() if friction is None else friction
        if not isinstance(friction, FrictionLaw):
            raise ValueError(f"friction must be a FrictionLaw or None, got {type(friction).__name__}")
        forces = SliderForces() if forces is None else forces
        if not isinstance(forces, SliderForces):
            raise ValueError(f"forces must be a SliderForces or None, got {type(forces).__name__}")
        amplifier = AmplifierLaw(f_hz=params.amp_cutoff_hz) if amplifier is None else amplifier
        if not isinstance(amplifier, AmplifierLaw):
            raise ValueError(f"amplifier must be an AmplifierLaw or None, got {type(amplifier).__name__}")
        piezo = PiezoLaw() if piezo is None else piezo
        if not isinstance(piezo, PiezoLaw):
            raise ValueError(f"piezo must be a PiezoLaw or None, got {type(piezo).__name__}")
        if piezo.hysteretic and amplifier.order != 1:
            raise ValueError("piezo: a Bouc-Wen hysteresis on the amplifier output is modelled with the "
                             "first-order amplifier only")
        terms = tuple(terms)
        for t in terms:
            if not isinstance(t, ForceTerm):
                raise ValueError(f"terms must be ForceTerm objects, got {type(t).__name__}")
        if sum(t.kind == "dahl" for t in terms) > 1:
            raise ValueError("at most one dahl term")
        if (not isinstance(substeps, (int, np.integer)) or isinstance(substeps, bool) or substeps < 1):
            raise ValueError(f"substeps must be an integer >= 1, got {substeps!r}")
        _number("fs_hz", fs_hz, positive=True)
        self.params, self.setup, self.friction, self.amplifier = params, setup, friction, amplifier
        self.piezo = piezo
        self.terms = terms + tuple(terms_from_forces(forces))
        self.forces = forces
        self.fs_hz = float(fs_hz)
        self.substeps = int(substeps)
        self._g = _g

        kp, kn, sp, sn = forces.resolved(params.mu)
        if friction.mu_s is not None:
            ratio = friction.mu_s / params.mu if params.mu > 0 else 1.0
            if ratio < 1.0:
                raise ValueError(f"friction.mu_s ({friction.mu_s}) must be >= mu ({params.mu})")
            sp, sn = kp * ratio, kn * ratio
        n = params.normal_force_n
        f = np.zeros(_g.N_FPAR)
        f[_g.P_K], f[_g.P_C], f[_g.P_D], f[_g.P_M], f[_g.P_MC] = params.k, params.c, params.d, params.M, params.m
        f[_g.P_TAU] = 1.0 / (2.0 * math.pi * params.amp_cutoff_hz)
        f[_g.P_AMP_ORDER] = float(amplifier.order)
        f[_g.P_W] = 2.0 * math.pi * amplifier.f_hz
        f[_g.P_ZETA] = amplifier.zeta
        f[_g.P_SLEW] = amplifier.slew_v_per_s
        f[_g.P_FK_POS], f[_g.P_FK_NEG] = kp * n, kn * n
        f[_g.P_FS_POS], f[_g.P_FS_NEG] = sp * n, sn * n
        f[_g.P_VS] = friction.v_s_m_s
        f[_g.P_DELTA] = {"coulomb": 0.0, "stribeck_exp": 1.0, "stribeck_gauss": 2.0, "lugre": 2.0,
                         "dahl": 0.0}[friction.kind]
        f[_g.P_SIG0] = friction.sigma0_n_per_m
        f[_g.P_SIG1] = friction.sigma1_n_s_per_m
        f[_g.P_SIG2] = friction.sigma2_n_s_per_m
        f[_g.P_DT] = 1.0 / self.fs_hz
        f[_g.P_TOL] = 1e-13
        f[_g.P_BOW], f[_g.P_SKEW], f[_g.P_VREF] = piezo.bow, piezo.skew, piezo.v_ref
        f[_g.P_NDAHL] = friction.dahl_exponent
        f[_g.P_BWA], f[_g.P_BWB], f[_g.P_BWG] = piezo.bw_alpha, piezo.bw_beta, piezo.bw_gamma
        if friction.kind == "dahl":
            f[_g.P_FS_POS], f[_g.P_FS_NEG] = f[_g.P_FK_POS], f[_g.P_FK_NEG]
        self._fpar = f
        self._free = friction.kind in ("dahl", "lugre")
        if self._free and setup == "idm":
            # the bristle state relaxes at sigma0 |v| / (mu N): keep RK4 within its stability
            # (rate x step < 2) up to slip speeds of V_SLIP_MAX; Dahl's exponent n steepens the
            # rate up to n 2^(n-1) times (at a reversal, F = -Fc)
            nd = friction.dahl_exponent
            rate = nd * 2.0 ** (nd - 1.0) * friction.sigma0_n_per_m * V_SLIP_MAX / max(min(kp, kn) * n, 1e-9)
            self.substeps = max(self.substeps, FREE_SUBSTEPS, math.ceil(rate / self.fs_hz / 2.0))
        self._tk = np.array([TERM_KINDS.index(t.kind) for t in self.terms], dtype=np.int64)
        self._tc = np.array([t.coef for t in self.terms], dtype=np.float64)
        self._ts = np.array([t.scale for t in self.terms], dtype=np.float64)
        self._tx = np.array([t.x0_m for t in self.terms], dtype=np.float64)
        self._y = np.zeros(_g.NY)
        self._amp = np.zeros(3)
        self._istate = np.zeros(2, dtype=np.int64)
        self._counters = np.zeros(_g.N_COUNTERS, dtype=np.int64)
        self._w = np.zeros((6, _g.NY))
        self._ynew = np.zeros(_g.NY)
        self._ytry = np.zeros(_g.NY)
        self.reset()

    def reset(self) -> None:
        """Back to rest at t = 0: everything 0, stuck (LuGre / Dahl: free, no deflection)."""
        self._y[:] = 0.0
        self._amp[:] = 0.0
        self._istate[:] = 0
        self._istate[0] = self._g.FREE if (self._free and self.setup == "idm") else self._g.STUCK
        self._counters[:] = 0
        self._fpar[self._g.P_E0] = self._fpar[self._g.P_ES] = 0.0

    takes_extension = True
    """run() takes a smooth part of the drive (EffectSet.drive_and_run passes creep this way)."""

    def run(self, drive_v: np.ndarray, extension_v: np.ndarray | None = None) -> np.ndarray:
        """Measured coordinate (m) at the START of each tick, then drive_v[i] (V) held over it.

        ``extension_v`` (n + 1 values at the tick instants, V; None: none): a smooth part of the
        drive that bypasses the amplifier and adds to its output, linear within each tick (its
        rate enters the piezo damper): the piezo's creep, l = d (Va + e(t)). State persists
        between calls (run(a); run(b) == run(concat(a, b)), extension_v continuing too)."""
        drive = np.ascontiguousarray(drive_v, dtype=np.float64)
        if drive.ndim != 1:
            raise ValueError(f"drive_v must be 1-D, got shape {drive.shape}")
        if not np.all(np.isfinite(drive)):
            raise ValueError("drive_v must be finite")
        ext = np.zeros(0) if extension_v is None else np.ascontiguousarray(extension_v, dtype=np.float64)
        if extension_v is not None and (ext.shape != (drive.shape[0] + 1,) or not np.all(np.isfinite(ext))):
            raise ValueError(f"extension_v must be {drive.shape[0] + 1} finite values (one per tick instant)")
        if extension_v is None:
            self._fpar[self._g.P_E0] = self._fpar[self._g.P_ES] = 0.0
        out = np.empty(drive.shape[0])
        if drive.shape[0]:
            self._g.run_ticks(drive, ext, out, self._y, self._amp, self._istate, self._counters, self._fpar,
                              self._tk, self._tc, self._ts, self._tx, self.substeps,
                              self.setup == "piezo", self.setup == "piezo", self._w, self._ynew, self._ytry)
        return out

    @property
    def state(self) -> dict:
        """x1_m, v1_m_s, x2_m, v2_m_s, va_v, h_v (piezo hysteresis), z_m (bristles), fh_n (Dahl
        term), mode, tick."""
        y = self._y
        names = {0: "stuck", 1: "slide+", -1: "slide-", 2: "free"}
        return {"x1_m": float(y[0]), "v1_m_s": float(y[1]), "x2_m": float(y[0] + y[2]),
                "v2_m_s": float(y[3]), "va_v": float(self._amp[0]), "h_v": float(self._amp[2]), "z_m": float(y[4]),
                "fh_n": float(y[5]), "mode": names[int(self._istate[0])], "tick": int(self._istate[1])}

    @property
    def switch_count(self) -> int:
        """Stick/slip switches so far (stick + breakaway + direct reversal)."""
        return int(self._counters[0] + self._counters[1] + self._counters[2])

    @property
    def event_counts(self) -> dict:
        c = self._counters
        return {"stick": int(c[0]), "breakaway": int(c[1]), "reversal": int(c[2]), "capped_ticks": int(c[3])}


def simulate_general(params: PlantParams, drive_v: np.ndarray, *, setup: str = "idm",
                     friction: FrictionLaw | None = None, terms: Sequence[ForceTerm] = (),
                     fs_hz: int = FS_HZ, substeps: int = 16, forces: SliderForces | None = None,
                     amplifier: AmplifierLaw | None = None, piezo: PiezoLaw | None = None) -> np.ndarray:
    """Fresh general plant at rest, run(drive_v): measured position per tick (m), the value at
    the START of tick i (the convention of Plant.run). ``drive_v``: commanded piezo voltage per
    tick, V."""
    return GeneralPlant(params, setup, friction=friction, terms=terms, forces=forces, amplifier=amplifier,
                        fs_hz=fs_hz, substeps=substeps, piezo=piezo).run(drive_v)
