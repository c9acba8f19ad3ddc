"""Physics a nominal model leaves out: one pluggable term per effect, composable.

Each effect is a small frozen dataclass with its parameters (SI units or fractions), bounds and
a typical magnitude for fitting, and acts in one of two places:

* on the **plant** (``apply_plant``): friction law, external forces, the amplifier corner. These
  keep each mode linear, so the exact stick-slip engine handles them as they are.
* on the **drive** (``operator``): a stateful, tick-by-tick transform of the commanded voltage
  before the amplifier low-pass (slew limit of the amplifier, piezo hysteresis, creep,
  nonlinearity). The piezo's own effects are thereby applied to the command rather than to the
  amplifier output: identical where the 16 us amplifier lag is short against the effect, and
  the difference is confined to the first ticks after an edge.

Effects compose with ``+`` into an :class:`EffectSet` (PySINDy style); the same classes serve
the host model, the emulator's device profiles (``[effects.NAME]`` tables) and the diagnosis.

>>> s = Tilt(angle_deg=0.5) + Hysteresis(width=0.1)
>>> [e.name for e in s]
['tilt', 'hysteresis']
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields, replace
from typing import ClassVar, Iterator

import numpy as np

from idmbench.model.constants import DT_S, V_MAX
from idmbench.model.params import PlantParams


class DriveOperator:
    """Stateful transform of the commanded voltage, tick by tick (chunking invariant).

    A ``SMOOTH`` operator (creep) adds a slowly varying part; :meth:`instants` gives that part
    at the tick instants 0..n, for a plant that takes it as a continuous extension of the piezo
    (:meth:`EffectSet.drive_and_run`) instead of a command held over each tick."""

    SMOOTH = False

    def reset(self) -> None: ...

    def instants(self, v: np.ndarray) -> np.ndarray:  # pragma: no cover - SMOOTH operators only
        raise NotImplementedError

    def __call__(self, v: np.ndarray) -> np.ndarray:  # pragma: no cover - interface
        raise NotImplementedError


@dataclass(frozen=True)
class Effect:
    """Base of every effect. Subclasses set ``name``, their fields, ``BOUNDS`` and ``SCALE``."""

    name: ClassVar[str] = ""
    what: ClassVar[str] = ""
    BOUNDS: ClassVar[dict[str, tuple[float, float]]] = {}
    SCALE: ClassVar[dict[str, float]] = {}
    """A typical magnitude of each parameter (first guess and step scale of a fit)."""

    def __add__(self, other: "Effect | EffectSet") -> "EffectSet":
        return EffectSet((self,)) + other

    @property
    def params(self) -> dict[str, float]:
        return {f.name: float(getattr(self, f.name)) for f in fields(self)}

    def with_params(self, **p: float) -> "Effect":
        return replace(self, **p)

    @classmethod
    def param_names(cls) -> tuple[str, ...]:
        return tuple(f.name for f in fields(cls))

    def validate(self) -> "Effect":
        for k, v in self.params.items():
            lo, hi = self.BOUNDS[k]
            if not (math.isfinite(v) and lo <= v <= hi):
                raise ValueError(f"{k}: {v:g} outside [{lo:g}, {hi:g}]")
        return self

    # hooks
    def apply_plant(self, params: PlantParams, forces: dict) -> PlantParams:
        """Change plant parameters or the slider-force dict (keys of SliderForces); return params."""
        return params

    def operator(self) -> DriveOperator | None:
        return None

    SMOOTH_DRIVE: ClassVar[bool] = False
    """True for the creep forms: their drift acts on the piezo extension continuously (linear
    within a tick, its rate in the damper), which needs the general plant's extension input."""
    GENERAL: ClassVar[bool] = False
    """True for effects whose law the exact (piecewise-linear) plant cannot hold: any of them in
    an EffectSet makes :meth:`EffectSet.make_plant` use the general plant
    (:mod:`idmbench.model.general_plant`)."""
    CONFLICTS: ClassVar[tuple[str, ...]] = ()
    """Members that cannot act together with this one (both set the same part of the model)."""
    SEEDED_BY: ClassVar[str] = ""
    """An exact member this (general) form refines, whose fit is the form's start in a
    diagnosis (:meth:`seeded`) instead of a grid: the two agree where the exact one holds."""

    def other_forms(self) -> str:
        """The same effect in other parametrisations a user may know ("" when none)."""
        return ""

    @classmethod
    def seeded(cls, sibling: "Effect") -> "Effect":
        """This form started from a fitted ``SEEDED_BY`` member: the parameters they share."""
        own = set(cls.param_names())
        return cls(**{k: min(max(v, cls.BOUNDS[k][0]), cls.BOUNDS[k][1]) for k, v in sibling.params.items() if k in own})

    @classmethod
    def seeded_starts(cls, sibling: "Effect") -> list["Effect"]:
        """The starts of this form from a fitted ``SEEDED_BY`` member (the form's own
        parameters it lacks gridded, where a form has any)."""
        return [cls.seeded(sibling)]

    def apply_general(self, params: PlantParams, spec: dict) -> None:
        """Add to the general plant's spec: ``friction`` (FrictionLaw keywords), ``terms``
        (ForceTerm list), ``amplifier`` (AmplifierLaw keywords). Only GENERAL effects."""

    def sensor_operator(self) -> DriveOperator | None:
        """A transform of the measured position (m), for effects outside the mechanics."""
        return None

    ORDER: ClassVar[int] = 50  # drive operators run in this order: amplifier first, then the piezo


# ---------------------------------------------------------------------------------- plant effects


@dataclass(frozen=True)
class Tilt(Effect):
    """Guide tilted by ``angle_deg`` (positive: forward is uphill): force -(M+m) g sin(a)."""

    name: ClassVar[str] = "tilt"
    what: ClassVar[str] = "guide tilt: a constant force along the guide"
    BOUNDS: ClassVar = {"angle_deg": (-10.0, 10.0)}
    SCALE: ClassVar = {"angle_deg": 0.5}
    angle_deg: float = 0.0

    def apply_plant(self, params, forces):
        a = math.radians(self.angle_deg)
        forces["f_ext_n"] = forces.get("f_ext_n", 0.0) - (params.M + params.m) * params.g * math.sin(a)
        return params


@dataclass(frozen=True)
class AsymmetricFriction(Effect):
    """Direction-dependent Coulomb friction: mu (1 + asymmetry) forward, mu (1 - asymmetry) back."""

    name: ClassVar[str] = "asymmetric_friction"
    what: ClassVar[str] = "direction-dependent friction"
    BOUNDS: ClassVar = {"asymmetry": (-0.5, 0.5)}
    SCALE: ClassVar = {"asymmetry": 0.03}
    asymmetry: float = 0.0

    def apply_plant(self, params, forces):
        forces["mu_k_pos"] = forces.get("mu_k_pos", params.mu) * (1 + self.asymmetry)
        forces["mu_k_neg"] = forces.get("mu_k_neg", params.mu) * (1 - self.asymmetry)
        return params


@dataclass(frozen=True)
class Stribeck(Effect):
    """Static friction above kinetic: breakaway at mu (1 + static_excess), sliding at mu."""

    name: ClassVar[str] = "stribeck"
    what: ClassVar[str] = "static friction above kinetic (breakaway threshold above the sliding friction)"
    BOUNDS: ClassVar = {"static_excess": (0.0, 2.0)}
    SCALE: ClassVar = {"static_excess": 0.3}
    static_excess: float = 0.0
    ORDER: ClassVar[int] = 60  # after asymmetry, so the excess scales each direction's kinetic value

    def apply_plant(self, params, forces):
        for d in ("pos", "neg"):
            forces[f"mu_s_{d}"] = forces.get(f"mu_k_{d}", params.mu) * (1 + self.static_excess)
        return params


@dataclass(frozen=True)
class ViscousFriction(Effect):
    """Viscous friction b v on the sliding slider, N s/m."""

    name: ClassVar[str] = "viscous_friction"
    what: ClassVar[str] = "viscous friction growing with slip speed"
    BOUNDS: ClassVar = {"b_n_s_per_m": (0.0, 1e4)}
    SCALE: ClassVar = {"b_n_s_per_m": 50.0}
    b_n_s_per_m: float = 0.0

    def apply_plant(self, params, forces):
        forces["viscous_n_s_per_m"] = forces.get("viscous_n_s_per_m", 0.0) + self.b_n_s_per_m
        return params


@dataclass(frozen=True)
class CableSpring(Effect):
    """A cable pulling the slider back towards where it started: -k (x1 - x0), N/m."""

    name: ClassVar[str] = "cable_spring"
    what: ClassVar[str] = "position-dependent cable force"
    BOUNDS: ClassVar = {"k_n_per_m": (0.0, 1e6), "x0_m": (-1.0, 1.0)}
    SCALE: ClassVar = {"k_n_per_m": 2000.0, "x0_m": 1e-5}
    ORDER: ClassVar[int] = 50
    k_n_per_m: float = 0.0
    x0_m: float = 0.0

    def apply_plant(self, params, forces):
        forces["cable_n_per_m"] = forces.get("cable_n_per_m", 0.0) + self.k_n_per_m
        forces["cable_x0_m"] = self.x0_m
        return params


@dataclass(frozen=True)
class AmpBandwidth(Effect):
    """Amplifier first-order corner below the nominal 10 kHz, Hz."""

    name: ClassVar[str] = "amp_bandwidth"
    what: ClassVar[str] = "amplifier bandwidth below the nominal"
    BOUNDS: ClassVar = {"cutoff_hz": (50.0, 1e6)}
    SCALE: ClassVar = {"cutoff_hz": 3000.0}
    cutoff_hz: float = 10_000.0

    def apply_plant(self, params, forces):
        return params.with_(amp_cutoff_hz=self.cutoff_hz)


# ---------------------------------------------------------------------------------- drive effects


class _Slew(DriveOperator):
    def __init__(self, max_step_v: float):
        self.max_step = max_step_v
        self.reset()

    def reset(self) -> None:
        self.v = 0.0

    def __call__(self, v):
        from idmbench.model._effect_kernels import slew

        out, self.v = slew(np.asarray(v, dtype=np.float64), self.v, self.max_step)
        return out


@dataclass(frozen=True)
class AmpSlewRate(Effect):
    """Amplifier output slew limit, V/s: a fast edge becomes a ramp (per-tick increment limited)."""

    name: ClassVar[str] = "amp_slew_rate"
    what: ClassVar[str] = "amplifier slew-rate limit"
    BOUNDS: ClassVar = {"slew_v_per_s": (1e3, 1e9)}
    SCALE: ClassVar = {"slew_v_per_s": 5e5}
    slew_v_per_s: float = 1e9
    ORDER: ClassVar[int] = 10

    def operator(self):
        return _Slew(self.slew_v_per_s * DT_S)


class _PlayHysteresis(DriveOperator):
    """Prandtl-Ishlinskii: a weighted sum of play (backlash) operators, rate-independent."""

    N_PLAYS = 8
    R_MAX_V = V_MAX / 4

    def __init__(self, width: float):
        self.r = self.R_MAX_V * np.arange(1, self.N_PLAYS + 1) / self.N_PLAYS
        # full 0..100 V cycle: branch separation 2 eta mean(r) = width x 100 V
        self.eta = width * V_MAX / (2 * float(np.mean(self.r)))
        self.reset()

    def reset(self) -> None:
        self.z = np.zeros(self.N_PLAYS)

    def __call__(self, v):
        from idmbench.model._effect_kernels import play

        return play(np.asarray(v, dtype=np.float64), self.z, self.r, self.eta)  # updates z in place


@dataclass(frozen=True)
class Hysteresis(Effect):
    """Piezo hysteresis (Prandtl-Ishlinskii): rising and falling branches differ by ``width``
    of the full stroke over a 0-100 V cycle."""

    name: ClassVar[str] = "hysteresis"
    what: ClassVar[str] = "piezo hysteresis: rising and falling branches differ"
    BOUNDS: ClassVar = {"width": (0.0, 0.4)}
    SCALE: ClassVar = {"width": 0.1}
    width: float = 0.0
    ORDER: ClassVar[int] = 30

    def operator(self):
        return _PlayHysteresis(self.width)


class _Creep(DriveOperator):
    """Creep as first-order relaxations of the voltage: relaxation j (time constant taus_s[j])
    adds weights[j] of each voltage change, reached as 1 - exp(-t / tau)."""

    def __init__(self, taus_s, weights):
        self.alpha = np.array([1 - math.exp(-DT_S / t) for t in taus_s])
        self.g = np.asarray(weights, dtype=np.float64)
        self.reset()

    def reset(self) -> None:
        self.w = np.zeros(len(self.alpha))

    def __call__(self, v):
        from idmbench.model._effect_kernels import creep

        return creep(np.asarray(v, dtype=np.float64), self.w, self.alpha, self.g)  # updates w in place

    SMOOTH = True

    def instants(self, v):
        from idmbench.model._effect_kernels import creep_instants

        return creep_instants(np.asarray(v, dtype=np.float64), self.w, self.alpha, self.g)


@dataclass(frozen=True)
class Creep(Effect):
    """Piezo creep: slow drift after a voltage change, ``rate`` of the change per decade of time
    (one relaxation per decade at TAUS_S: no short-time cut-off; :class:`CreepLog` has one)."""

    name: ClassVar[str] = "creep"
    what: ClassVar[str] = "piezo creep: slow drift after a voltage change"
    BOUNDS: ClassVar = {"rate": (0.0, 0.2)}
    SCALE: ClassVar = {"rate": 0.02}
    TAUS_S: ClassVar[tuple[float, ...]] = (3e-3, 3e-2, 3e-1, 3.0)
    rate: float = 0.0
    ORDER: ClassVar[int] = 40
    SMOOTH_DRIVE: ClassVar[bool] = True

    def operator(self):
        return _Creep(self.TAUS_S, [self.rate] * len(self.TAUS_S))


class _Bow(DriveOperator):
    def __init__(self, n: float):
        self.n = n

    def reset(self) -> None:
        pass

    def __call__(self, v):
        v = np.asarray(v, dtype=np.float64)
        return v + 4 * self.n * v * (V_MAX - v) / V_MAX


@dataclass(frozen=True)
class PiezoNonlinearity(Effect):
    """Single-valued curved piezo response: extension bows by ``bow`` of the full stroke at 50 V
    (same extension at 0 and 100 V)."""

    name: ClassVar[str] = "piezo_nonlinearity"
    what: ClassVar[str] = "piezo nonlinearity: single-valued but curved response"
    BOUNDS: ClassVar = {"bow": (-0.2, 0.2)}
    SCALE: ClassVar = {"bow": 0.04}
    bow: float = 0.0
    ORDER: ClassVar[int] = 20

    def operator(self):
        return _Bow(self.bow)


class _Vibration(DriveOperator):
    """Adds a sinusoid to the measured position, phase-continuous across chunks."""

    def __init__(self, amplitude_m: float, freq_hz: float):
        self.a, self.w = amplitude_m, 2 * math.pi * freq_hz * DT_S
        self.reset()

    def reset(self) -> None:
        self.tick = 0

    def __call__(self, x):
        i = self.tick + np.arange(len(x))
        self.tick += len(x)
        return np.asarray(x) + self.a * np.sin(self.w * i)


@dataclass(frozen=True)
class FloorVibration(Effect):
    """Not in the diagnosis library, on purpose: a floor vibration seen by the interferometer
    (an additive sinusoid on the measured position). Device profiles can hide it to show that
    ``diagnose`` says "unexplained" when no library effect fits."""

    name: ClassVar[str] = "floor_vibration"
    what: ClassVar[str] = "floor vibration seen by the interferometer (outside the diagnosis library)"
    BOUNDS: ClassVar = {"amplitude_m": (0.0, 1e-5), "freq_hz": (0.1, 5000.0)}
    SCALE: ClassVar = {"amplitude_m": 1e-8, "freq_hz": 50.0}
    amplitude_m: float = 0.0
    freq_hz: float = 50.0

    def sensor_operator(self) -> DriveOperator:
        return _Vibration(self.amplitude_m, self.freq_hz)


# ------------------------------------------------------------------ other forms of the drive effects


class _BoucWen(DriveOperator):
    def __init__(self, alpha: float, beta: float, gamma: float):
        self.p = (alpha, beta, gamma)
        self.reset()

    def reset(self) -> None:
        self.state = np.zeros(2)  # last voltage, V; hysteretic voltage h, V

    def __call__(self, v):
        from idmbench.model._form_kernels import bouc_wen

        return bouc_wen(np.asarray(v, dtype=np.float64), self.state, *self.p)


@dataclass(frozen=True)
class BoucWenHysteresis(Effect):
    """Piezo hysteresis as a Bouc-Wen loop in the voltage domain: the piezo sees V - h with
    dh/dt = alpha dV/dt - beta |dV/dt| h - gamma dV/dt |h| (beta, gamma in 1/V; the gain of the
    loop is absorbed by d). Rate-independent like Prandtl-Ishlinskii, but its loop widens over
    the first cycles from the virgin state and its branches are exponential in V."""

    name: ClassVar[str] = "hysteresis_bouc_wen"
    what: ClassVar[str] = "piezo hysteresis, Bouc-Wen form: rising and falling branches differ"
    BOUNDS: ClassVar = {"alpha": (0.0, 0.9), "beta": (0.0, 0.2), "gamma": (-0.2, 0.2)}
    SCALE: ClassVar = {"alpha": 0.1, "beta": 0.005, "gamma": 0.005}
    alpha: float = 0.0
    beta: float = 0.01
    gamma: float = 0.0
    ORDER: ClassVar[int] = 30

    def operator(self):
        return _BoucWen(self.alpha, self.beta, self.gamma)


class _DirectionalCreep(DriveOperator):
    def __init__(self, g_up: float, tau_up: float, g_dn: float, tau_dn: float):
        self.p = (1 - math.exp(-DT_S / tau_up), g_up, 1 - math.exp(-DT_S / tau_dn), g_dn)
        self.reset()

    def reset(self) -> None:
        self.state = np.zeros(5)

    def __call__(self, v):
        from idmbench.model._form_kernels import lag_by_direction

        return lag_by_direction(np.asarray(v, dtype=np.float64), self.state, *self.p)

    SMOOTH = True

    def instants(self, v):
        from idmbench.model._form_kernels import lag_by_direction_instants

        return lag_by_direction_instants(np.asarray(v, dtype=np.float64), self.state, *self.p)


class _TwoLagCreep(DriveOperator):
    def __init__(self, g1: float, tau1: float, g2: float, tau2: float):
        self.p = (1 - math.exp(-DT_S / tau1), g1, 1 - math.exp(-DT_S / tau2), g2)
        self.reset()

    def reset(self) -> None:
        self.w = np.zeros(2)

    def __call__(self, v):
        from idmbench.model._form_kernels import two_lags

        return two_lags(np.asarray(v, dtype=np.float64), self.w, *self.p)

    SMOOTH = True

    def instants(self, v):
        from idmbench.model._form_kernels import two_lags_instants

        return two_lags_instants(np.asarray(v, dtype=np.float64), self.w, *self.p)


@dataclass(frozen=True)
class CreepExponential(Effect):
    """Piezo creep as one or two exponential relaxations: after a voltage step dV the piezo
    drifts by dV (a1 (1 - exp(-t / tau1_s)) + a2 (1 - exp(-t / tau2_s))); a2 = 0 is one."""

    name: ClassVar[str] = "creep_exponential"
    what: ClassVar[str] = "piezo creep, one or two exponential relaxations"
    BOUNDS: ClassVar = {"a1": (0.0, 0.3), "tau1_s": (2e-4, 100.0), "a2": (0.0, 0.3), "tau2_s": (2e-4, 100.0)}
    SCALE: ClassVar = {"a1": 0.01, "tau1_s": 0.01, "a2": 0.01, "tau2_s": 0.1}
    a1: float = 0.0
    tau1_s: float = 0.01
    a2: float = 0.0
    tau2_s: float = 0.2
    ORDER: ClassVar[int] = 40
    SMOOTH_DRIVE: ClassVar[bool] = True

    def operator(self):
        return _TwoLagCreep(self.a1, self.tau1_s, self.a2, self.tau2_s)


@dataclass(frozen=True)
class CreepAsymmetric(Effect):
    """Piezo creep that differs between rising and falling voltage (thesis Table 4.1: 1-2 %
    in 20-30 s rising, 7-8 % in 60-80 s falling): each direction's voltage changes relax by
    ``a_rise`` over ``tau_rise_s`` and ``a_fall`` over ``tau_fall_s`` (first-order each)."""

    name: ClassVar[str] = "creep_asymmetric"
    what: ClassVar[str] = "piezo creep, different after rising and after falling voltage"
    BOUNDS: ClassVar = {"a_rise": (0.0, 0.3), "tau_rise_s": (2e-4, 100.0), "a_fall": (0.0, 0.3),
                        "tau_fall_s": (2e-4, 100.0)}
    SCALE: ClassVar = {"a_rise": 0.01, "tau_rise_s": 0.05, "a_fall": 0.01, "tau_fall_s": 0.05}
    a_rise: float = 0.0
    tau_rise_s: float = 0.05
    a_fall: float = 0.0
    tau_fall_s: float = 0.05
    ORDER: ClassVar[int] = 40
    SMOOTH_DRIVE: ClassVar[bool] = True

    def operator(self):
        return _DirectionalCreep(self.a_rise, self.tau_rise_s, self.a_fall, self.tau_fall_s)


@dataclass(frozen=True)
class CreepLog(Effect):
    """Piezo creep logarithmic in time with a short-time cut-off: after a voltage step dV the
    piezo drifts by rate dV log10(1 + t / t0_s). Realised as PER_DECADE relaxations per decade,
    time constants from t0_s / 10 to TAU_MAX_S, weighted exp(-t0 / tau) / PER_DECADE: the
    quadrature of log(1 + t/t0) = int (1 - exp(-t/tau)) exp(-t0/tau) dtau/tau, within 0.1 % of
    the log over 1e-4..100 s (tests/test_effect_forms.py)."""

    name: ClassVar[str] = "creep_log"
    what: ClassVar[str] = "piezo creep, logarithmic in time after a short-time cut-off t0"
    BOUNDS: ClassVar = {"rate": (0.0, 0.2), "t0_s": (1e-4, 0.1)}
    SCALE: ClassVar = {"rate": 0.02, "t0_s": 1e-3}
    rate: float = 0.0
    t0_s: float = 1e-3
    ORDER: ClassVar[int] = 40
    SMOOTH_DRIVE: ClassVar[bool] = True
    SEEDED_BY: ClassVar[str] = "creep"  # the same rate per decade, without the cut-off
    SEED_T0_S: ClassVar[tuple[float, ...]] = (1e-4, 1e-3, 1e-2, 0.1)
    """The cut-offs a diagnosis starts from, each with the fitted creep's rate."""
    PER_DECADE: ClassVar[int] = 3
    TAU_MAX_S: ClassVar[float] = 1e4
    """Far beyond any recording (the truncated tail drifts by t / TAU_MAX_S / ln 10 of rate)."""

    def taus_and_weights(self) -> tuple[np.ndarray, np.ndarray]:
        """The relaxations' time constants (s) and their weights (fractions of a voltage change)."""
        k = self.PER_DECADE
        j = np.arange(-k, math.ceil(k * math.log10(self.TAU_MAX_S / self.t0_s)) + 1)
        taus = self.t0_s * 10.0 ** (j / k)
        return taus, self.rate * np.exp(-self.t0_s / taus) / k

    def operator(self):
        return _Creep(*self.taus_and_weights())

    @classmethod
    def seeded_starts(cls, sibling: "Effect") -> list["Effect"]:
        return [cls.seeded(sibling).with_params(t0_s=t0) for t0 in cls.SEED_T0_S]


# ------------------------------------------------ forms that need the general plant (general_plant.py)


@dataclass(frozen=True)
class StribeckExponential(Stribeck):
    """Friction that decays with slip speed, exponential Stribeck curve: breakaway at
    mu (1 + static_excess), sliding at mu(v) = mu (1 + static_excess exp(-|v| / v_s_m_s))."""

    name: ClassVar[str] = "stribeck_exponential"
    what: ClassVar[str] = "friction decaying with slip speed (Stribeck curve, exponential)"
    BOUNDS: ClassVar = {"static_excess": (0.0, 2.0), "v_s_m_s": (1e-6, 1.0)}
    SCALE: ClassVar = {"static_excess": 0.3, "v_s_m_s": 1e-3}
    GENERAL: ClassVar[bool] = True
    KIND: ClassVar[str] = "stribeck_exp"
    static_excess: float = 0.0
    v_s_m_s: float = 1e-3

    def apply_general(self, params, spec):
        spec["friction"] = {**spec.get("friction", {}), "kind": self.KIND, "v_s_m_s": self.v_s_m_s}


@dataclass(frozen=True)
class StribeckGaussian(StribeckExponential):
    """As :class:`StribeckExponential` with the Gaussian curve exp(-(v / v_s_m_s)^2)."""

    name: ClassVar[str] = "stribeck_gaussian"
    what: ClassVar[str] = "friction decaying with slip speed (Stribeck curve, Gaussian)"
    KIND: ClassVar[str] = "stribeck_gauss"


@dataclass(frozen=True)
class FrictionDahl(Effect):
    """Pre-sliding friction, Dahl's model: the friction force F follows
    dF/dx = sigma0 |1 - F / (mu N) sgn v|^n sgn(1 - F / (mu N) sgn v) (no stuck mode; a
    micro-slip of ~mu N / sigma0 under any force below breakaway), sigma0 N/m; ``exponent`` n
    (1: the classic Dahl model; above 1 the force nears mu N algebraically once it slides)."""

    name: ClassVar[str] = "friction_dahl"
    what: ClassVar[str] = "pre-sliding friction (Dahl): the contact yields elastically before it slips"
    BOUNDS: ClassVar = {"sigma0_n_per_m": (1e3, 1e8), "exponent": (1.0, 3.0)}
    SCALE: ClassVar = {"sigma0_n_per_m": 1e6, "exponent": 0.5}
    GENERAL: ClassVar[bool] = True
    sigma0_n_per_m: float = 3e6
    exponent: float = 1.0

    def apply_general(self, params, spec):
        spec["friction"] = {**spec.get("friction", {}), "kind": "dahl", "sigma0_n_per_m": self.sigma0_n_per_m,
                            "dahl_exponent": self.exponent}


@dataclass(frozen=True)
class FrictionLuGre(Stribeck):
    """Pre-sliding friction, LuGre model: bristles of stiffness sigma0 (N/m) and damping sigma1
    (N s/m), F = sigma0 z + sigma1 z', z' = v - sigma0 |v| z / g(v), with the Gaussian Stribeck
    curve g(v) = mu N (1 + static_excess exp(-(v / v_s_m_s)^2))."""

    name: ClassVar[str] = "friction_lugre"
    what: ClassVar[str] = "pre-sliding friction (LuGre): elastic bristles and a Stribeck curve"
    BOUNDS: ClassVar = {"sigma0_n_per_m": (1e3, 1e8), "sigma1_n_s_per_m": (0.0, 1e4),
                        "static_excess": (0.0, 2.0), "v_s_m_s": (1e-6, 1.0)}
    SCALE: ClassVar = {"sigma0_n_per_m": 1e6, "sigma1_n_s_per_m": 50.0, "static_excess": 0.3, "v_s_m_s": 1e-3}
    GENERAL: ClassVar[bool] = True
    sigma0_n_per_m: float = 3e6
    sigma1_n_s_per_m: float = 0.0
    static_excess: float = 0.0
    v_s_m_s: float = 1e-3

    def apply_general(self, params, spec):
        spec["friction"] = {**spec.get("friction", {}), "kind": "lugre", "sigma0_n_per_m": self.sigma0_n_per_m,
                            "sigma1_n_s_per_m": self.sigma1_n_s_per_m, "v_s_m_s": self.v_s_m_s}


@dataclass(frozen=True)
class CableSaturating(Effect):
    """A cable whose pull saturates: -f_sat_n tanh(k_n_per_m (x1 - x0_m) / f_sat_n), N (a linear
    spring k near its anchor x0, at most f_sat_n far from it; f_sat_n -> inf is ``cable_spring``)."""

    name: ClassVar[str] = "cable_saturating"
    what: ClassVar[str] = "position-dependent cable force that saturates away from its anchor"
    BOUNDS: ClassVar = {"k_n_per_m": (0.0, 1e6), "x0_m": (-1.0, 1.0), "f_sat_n": (1e-4, 100.0)}
    SCALE: ClassVar = {"k_n_per_m": 2000.0, "x0_m": 1e-5, "f_sat_n": 0.1}
    GENERAL: ClassVar[bool] = True
    k_n_per_m: float = 0.0
    x0_m: float = 0.0
    f_sat_n: float = 10.0

    def apply_general(self, params, spec):
        from idmbench.model.general_plant import ForceTerm

        if self.k_n_per_m > 0:
            spec.setdefault("terms", []).append(
                ForceTerm("tanh_x", -self.f_sat_n, self.f_sat_n / self.k_n_per_m, self.x0_m))


@dataclass(frozen=True)
class AmpSecondOrder(Effect):
    """Amplifier of second order instead of the nominal first: w^2 / (s^2 + 2 zeta w s + w^2),
    w = 2 pi cutoff_hz (zeta < 0.7: the piezo voltage rings after an edge)."""

    name: ClassVar[str] = "amp_second_order"
    what: ClassVar[str] = "amplifier of second order (corner and damping)"
    BOUNDS: ClassVar = {"cutoff_hz": (50.0, 1e6), "zeta": (0.05, 5.0)}
    SCALE: ClassVar = {"cutoff_hz": 3000.0, "zeta": 0.2}
    GENERAL: ClassVar[bool] = True
    CONFLICTS: ClassVar[tuple[str, ...]] = ("amp_slew_continuous", "amp_bandwidth")
    cutoff_hz: float = 10_000.0
    zeta: float = 1.0

    def apply_general(self, params, spec):
        spec["amplifier"] = {**spec.get("amplifier", {}), "order": 2, "f_hz": self.cutoff_hz, "zeta": self.zeta}


@dataclass(frozen=True)
class AmpSlewContinuous(Effect):
    """Amplifier output rate limited in continuous time: dVa/dt = clip((Vc - Va) / tau, +-slew),
    V/s (``amp_slew_rate`` limits the command's change per tick instead)."""

    name: ClassVar[str] = "amp_slew_continuous"
    what: ClassVar[str] = "amplifier slew-rate limit (on the output, continuous)"
    BOUNDS: ClassVar = {"slew_v_per_s": (1e3, 1e9)}
    SCALE: ClassVar = {"slew_v_per_s": 5e5}
    GENERAL: ClassVar[bool] = True
    CONFLICTS: ClassVar[tuple[str, ...]] = ("amp_second_order",)
    slew_v_per_s: float = 1e9

    def apply_general(self, params, spec):
        spec["amplifier"] = {**spec.get("amplifier", {}), "order": 1, "slew_v_per_s": self.slew_v_per_s}


@dataclass(frozen=True)
class PiezoPolynomial(Effect):
    """Single-valued curved piezo response on the amplifier OUTPUT Va (where the piezo is):
    extension d (Va + 4 s (1 - s) (bow + skew (2 s - 1)) 100 V), s = Va / 100 V, i.e. the
    chord from 0 to 100 V bent by ``bow`` of the stroke at 50 V and ``skew`` (a cubic part,
    antisymmetric about 50 V). Every cubic through 0 V is this form (its gain is d's). Unlike
    ``piezo_nonlinearity`` (the bow on the commanded voltage, before the amplifier), it holds
    through the amplifier's transient after a large step, where a stick-slip edge is."""

    name: ClassVar[str] = "piezo_polynomial"
    what: ClassVar[str] = "piezo nonlinearity on the amplifier output (a cubic: bow and skew)"
    BOUNDS: ClassVar = {"bow": (-0.15, 0.15), "skew": (-0.09, 0.09)}  # |bow| + |skew| < 0.25: monotonic
    SCALE: ClassVar = {"bow": 0.04, "skew": 0.02}
    GENERAL: ClassVar[bool] = True
    CONFLICTS: ClassVar[tuple[str, ...]] = ("piezo_nonlinearity",)
    SEEDED_BY: ClassVar[str] = "piezo_nonlinearity"  # the same static bow, held per tick on the command
    bow: float = 0.0
    skew: float = 0.0

    def apply_general(self, params, spec):
        spec["piezo"] = {**spec.get("piezo", {}), "bow": self.bow, "skew": self.skew, "v_ref": V_MAX}

    def other_forms(self) -> str:
        a, b = self.bow - self.skew, 2.0 * self.skew  # dev = 4 s (1 - s) (a + b s)
        g1 = 1.0 + 4.0 * a
        return (f"l = d' (Va + a2 Va^2 / 100 V + a3 Va^3 / (100 V)^2) with a2 = {4.0 * (b - a) / g1:.4g}, "
                f"a3 = {-4.0 * b / g1 + 0.0:.4g}, d' = {g1:.4g} d")

    @staticmethod
    def from_quadratic(a2: float, v_ref: float = V_MAX) -> "PiezoPolynomial":
        """The form of an extension proportional to Va + a2 Va^2 / v_ref (any gain, any v_ref):
        over 0..100 V its chord deviation is 4 s (1 - s) bow with bow = -a2 (100 V / v_ref) /
        (4 (1 + a2 100 V / v_ref)) (a quadratic has no skew)."""
        q = a2 * V_MAX / v_ref
        return PiezoPolynomial(bow=-q / (4.0 * (1.0 + q)))


@dataclass(frozen=True)
class BoucWenOutput(BoucWenHysteresis):
    """Piezo hysteresis as the Bouc-Wen loop of :class:`BoucWenHysteresis`, on the amplifier
    OUTPUT Va (where the piezo is): the piezo sees Va - h, dh/dt = alpha dVa/dt - beta |dVa/dt| h
    - gamma dVa/dt |h|. The two agree on slow drives; after a step of tens of volts in one tick
    (a rig step, the fall of a sawtooth) the loop of the amplifier's transient is not the
    amplifier's transient of the looped command, and a stick-slip edge is there."""

    name: ClassVar[str] = "hysteresis_bouc_wen_output"
    what: ClassVar[str] = "piezo hysteresis, Bouc-Wen form, on the amplifier output"
    GENERAL: ClassVar[bool] = True
    CONFLICTS: ClassVar[tuple[str, ...]] = ("hysteresis_bouc_wen", "amp_second_order")  # first-order amplifier only
    SEEDED_BY: ClassVar[str] = "hysteresis_bouc_wen"  # the same loop, held per tick on the command

    def operator(self):
        return None

    def apply_general(self, params, spec):
        spec["piezo"] = {**spec.get("piezo", {}), "bw_alpha": self.alpha, "bw_beta": self.beta,
                         "bw_gamma": self.gamma}


FORMS: dict[str, str] = {
    "hysteresis": "hysteresis", "hysteresis_bouc_wen": "hysteresis", "hysteresis_bouc_wen_output": "hysteresis",
    "creep": "creep", "creep_exponential": "creep", "creep_asymmetric": "creep", "creep_log": "creep",
    "stribeck_exponential": "stribeck", "stribeck_gaussian": "stribeck",
    "friction_dahl": "pre_sliding_friction", "friction_lugre": "pre_sliding_friction",
    "cable_saturating": "cable_spring",
    "amp_second_order": "amp_bandwidth",
    "amp_slew_continuous": "amp_slew_rate",
    "piezo_polynomial": "piezo_nonlinearity",
}
"""The physics each library member is a form of (members not listed are their own)."""


def conflict(a: str, b: str) -> bool:
    """Whether library members a and b cannot act together (both set the same part of the model)."""
    return b in LIBRARY[a].CONFLICTS or a in LIBRARY[b].CONFLICTS


def physics_of(name: str) -> str:
    """The physics (family) a library member describes: its forms share one."""
    return FORMS.get(name, name)


LIBRARY: dict[str, type[Effect]] = {
    cls.name: cls
    for cls in (Tilt, AsymmetricFriction, Stribeck, ViscousFriction, CableSpring, AmpBandwidth, AmpSlewRate,
                Hysteresis, BoucWenHysteresis, Creep, CreepExponential, CreepAsymmetric, CreepLog, PiezoNonlinearity,
                StribeckExponential, StribeckGaussian, FrictionDahl, FrictionLuGre, CableSaturating, AmpSecondOrder,
                AmpSlewContinuous, PiezoPolynomial, BoucWenOutput)
}
"""Every effect of the diagnosis library by its name (the names the diagnosis reports)."""

EXTRAS: dict[str, type[Effect]] = {FloorVibration.name: FloorVibration}
"""Effects device profiles may hold that the diagnosis library leaves out (demonstrations)."""


GENERAL_SUBSTEPS = 8
"""RK4 steps per tick of the general plant in the host model and the diagnosis fits
(benchmarks/general_plant_convergence.py: per-cycle steps within ~0.05 nm of the finest)."""


class _Chain(DriveOperator):
    def __init__(self, ops: list[DriveOperator]):
        self.ops = ops

    def reset(self) -> None:
        for op in self.ops:
            op.reset()

    def __call__(self, v):
        for op in self.ops:
            v = op(v)
        return v

    @property
    def SMOOTH(self) -> bool:  # noqa: N802 - the DriveOperator flag
        return any(op.SMOOTH for op in self.ops)

    def split(self, v: np.ndarray) -> tuple[np.ndarray, np.ndarray | None]:
        """(command held over each tick, V; smooth part at the tick instants 0..n, V, or None).

        The smooth operators (creep, last in ORDER) add to the command; a smooth operator after
        another sees the command plus the earlier smooth part at the tick starts."""
        smooth = None
        for op in self.ops:
            if op.SMOOTH:
                e = op.instants(v if smooth is None else v + smooth[:-1])
                smooth = e if smooth is None else smooth + e
            else:
                v = op(v)
        return v, smooth


@dataclass(frozen=True)
class EffectSet:
    """An ordered, composable collection of effects (at most one of each name)."""

    effects: tuple[Effect, ...] = ()

    def __post_init__(self) -> None:
        names = [e.name for e in self.effects]
        if len(set(names)) != len(names):
            raise ValueError(f"an effect appears twice: {names}")
        for e in self.effects:
            clash = {n for n in names if n in e.CONFLICTS}
            if clash:
                raise ValueError(f"{e.name} cannot act together with {', '.join(sorted(clash))}")

    def __add__(self, other: "Effect | EffectSet") -> "EffectSet":
        more = other.effects if isinstance(other, EffectSet) else (other,)
        return EffectSet(self.effects + tuple(more))

    def __iter__(self) -> Iterator[Effect]:
        return iter(self.effects)

    def __len__(self) -> int:
        return len(self.effects)

    def __bool__(self) -> bool:
        return bool(self.effects)

    def plant(self, params: PlantParams) -> tuple[PlantParams, dict]:
        """Plant parameters and SliderForces keyword arguments with the plant effects applied."""
        forces: dict = {}
        for e in sorted(self.effects, key=lambda e: e.ORDER):
            params = e.apply_plant(params, forces)
        return params, forces

    def planar_plant(self, params):
        """The planar stage's plant with the effects applied: (PlanarParams, ext force (fx, fy) N,
        ext moment N m). Planar effects define ``apply_planar(params, force, moment)``; drive effects
        act per channel (:meth:`drive_operator`); an effect of the 1-D slider or sensor is refused."""
        from idmbench.model.planar_effects import apply_planar_effects

        for e in self.effects:
            if not hasattr(e, "apply_planar") and (type(e).apply_plant is not Effect.apply_plant
                                                   or type(e).sensor_operator is not Effect.sensor_operator):
                raise ValueError(f"[effects.{e.name}] acts on the linear bench's slider or laser, not on the planar stage")
        return apply_planar_effects([e for e in self.effects if hasattr(e, "apply_planar")], params)

    @property
    def needs_general_plant(self) -> bool:
        """An effect's law the exact plant cannot hold, or creep (a continuous piezo extension)."""
        return any(e.GENERAL or e.SMOOTH_DRIVE for e in self.effects)

    @staticmethod
    def drive_and_run(plant, op: DriveOperator | None, v: np.ndarray) -> np.ndarray:
        """The drive operators, then ``plant.run``: a smooth part (creep) goes in as the piezo's
        continuous extension where the plant takes one (the general plant), else held per tick."""
        if op is None:
            return plant.run(v)
        if op.SMOOTH and getattr(plant, "takes_extension", False):
            cmd, ext = op.split(v)
            return plant.run(cmd, extension_v=ext)
        return plant.run(op(v))

    def make_plant(self, params: PlantParams, setup: str, *, fs_hz: float, substeps: int = 8,
                   general_substeps: int = GENERAL_SUBSTEPS):
        """The plant these effects act on: the exact :class:`~idmbench.model.plant.Plant` (with
        ``substeps`` event sub-points), or, when an effect's law needs it, a
        :class:`~idmbench.model.general_plant.GeneralPlant` (``general_substeps`` RK4 steps per
        tick). Both run(drive_v) and reset() alike. Drive operators are not included."""
        from idmbench.model.plant import Plant, SliderForces

        params, forces = self.plant(params)
        if not self.needs_general_plant:
            return Plant(params, setup, forces=SliderForces(**forces), fs_hz=fs_hz, substeps=substeps)
        from idmbench.model.general_plant import AmplifierLaw, FrictionLaw, GeneralPlant, PiezoLaw

        spec: dict = {}
        for e in sorted(self.effects, key=lambda e: e.ORDER):
            if e.GENERAL:
                e.apply_general(params, spec)
        amp = spec.get("amplifier")
        if amp is not None and amp.get("order", 1) == 1:
            amp = {**amp, "f_hz": params.amp_cutoff_hz}
        return GeneralPlant(params, setup, friction=FrictionLaw(**spec.get("friction", {})),
                            terms=spec.get("terms", ()), forces=SliderForces(**forces),
                            amplifier=None if amp is None else AmplifierLaw(**amp),
                            piezo=PiezoLaw(**spec["piezo"]) if "piezo" in spec else None,
                            fs_hz=fs_hz, substeps=general_substeps)

    def drive_operator(self) -> DriveOperator | None:
        ops = [op for e in sorted(self.effects, key=lambda e: e.ORDER) if (op := e.operator()) is not None]
        return _Chain(ops) if ops else None

    def sensor_operator(self) -> DriveOperator | None:
        ops = [op for e in self.effects if (op := e.sensor_operator()) is not None]
        return _Chain(ops) if ops else None

    def as_dict(self) -> dict[str, dict[str, float]]:
        return {e.name: e.params for e in self.effects}


def known_effects() -> dict[str, type[Effect]]:
    """Every effect a profile may name: the library, the extras, the planar stage's."""
    from idmbench.model.planar_effects import PLANAR_LIBRARY  # that module builds on this one

    return {**LIBRARY, **EXTRAS, **PLANAR_LIBRARY}


def effects_from_dict(raw: dict, library: dict[str, type[Effect]] | None = None) -> EffectSet:
    """``{"tilt": {"angle_deg": 0.5}, ...}`` (the [effects] table) -> EffectSet; ValueError names the key.

    ``library``: the effects allowed (default :func:`known_effects`)."""
    library = known_effects() if library is None else library
    out = []
    for name, params in raw.items():
        cls = library.get(name)
        if cls is None:
            raise ValueError(f"[effects] {name}: unknown effect (known: {', '.join(library)})")
        if not isinstance(params, dict):
            raise ValueError(f"[effects] {name}: must be a table of parameters")
        known = cls.param_names()
        for k, v in params.items():
            if k not in known:
                raise ValueError(f"[effects.{name}] {k}: unknown parameter (known: {', '.join(known)})")
            if not isinstance(v, (int, float)) or isinstance(v, bool):
                raise ValueError(f"[effects.{name}] {k}: must be a number, got {v!r}")
        try:
            out.append(cls(**{k: float(v) for k, v in params.items()}).validate())
        except ValueError as exc:
            raise ValueError(f"[effects.{name}] {exc}") from None
    return EffectSet(tuple(out))
