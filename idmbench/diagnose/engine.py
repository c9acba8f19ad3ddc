"""The diagnosis procedure (docs/diagnosis.md):

1. refit the nominal parameters (k, c, d, mu) jointly on all recordings;
2. estimate the noise floor (settled holds, never below the quantisation);
3. test whether what is left is significant;
4. locate it (recordings, part of the cycle, direction, amplitude, frequency, travel);
5. fit each candidate effect of the library with the nominal parameters refitted alongside;
6. select by BIC on the effective number of independent residuals, name equivalent
   explanations, and say so when nothing in the library explains the difference.
"""

from __future__ import annotations

import math
import multiprocessing as mp
import os
from concurrent.futures import ProcessPoolExecutor
from contextlib import contextmanager
from dataclasses import dataclass, field, replace
from itertools import product
from typing import TYPE_CHECKING, Callable, Protocol

import numpy as np
from idmbench.diagnose import locate, search
from idmbench.diagnose.fitting import Fit, Problem, fit
from idmbench.ident._blas import single_threaded_blas
from idmbench.ident.errors import IdentificationError
from idmbench.ident.estimate import identify
from idmbench.ident.prepare import Prepared, prepare_all
from idmbench.ident.stats import autocorr_time
from idmbench.model.effects import LIBRARY, Effect, EffectSet, conflict, physics_of
from idmbench.model.params import PlantParams
from idmbench.recording import Recording

if TYPE_CHECKING:
    from idmbench.diagnose.discover import Discovery

SIGNIFICANT_RATIO = 1.5
"""The nominal residual is a real discrepancy when its rms exceeds this many noise floors."""
EXPLAINED_RATIO = 2.0
"""An explanation is complete when it brings the rms within this many noise floors ..."""
EXPLAINED_CUT = 0.3
"""... or below this fraction of the nominal rms (an effect of another form than ours)."""
MIN_DELTA_BIC = -10.0
"""A candidate must beat the nominal model by at least this much (strong evidence)."""
EQUIVALENT_RMS = 0.03
"""Two explanations whose rms differ by less than this (relative) are equivalent."""
ACF_LAG = 400
MAX_EFFECTS = 3
"""Forward selection adds effects one at a time up to this many."""
ADD_TRIES = 4
"""At each forward step, the best this many remaining candidates (by their own delta BIC) are
tried jointly with what is already selected."""
SAME_FORCE = {"tilt", "asymmetric_friction"}
"""Members that are the same physics in 1-D (a constant force ~ mu N): never added together."""

PRE_SLIDING = ("friction_dahl", "friction_lugre")
"""The pre-sliding friction forms (no stuck mode, a stiff bristle state: 32 to hundreds of RK4
steps per tick) are fitted only when the data ask for them: along the other general-plant
forms when the recorded slider moves where the refitted model holds it at rest
(:func:`locate.held_motion`) and the piezo rig, its slider clamped, does not move as much there
(motion at rest on both is the sensor's or the frame's: :func:`_held_ratio`), else last, when
the exact and the general forms would all leave the data unexplained (more than
EXPLAINED_RATIO noise floors and EXPLAINED_CUT of the nominal rms: a stiff contact yields by
less than the noise; its imprint is then only in how far each slip goes) and a slider effect
could still explain them (:func:`_rig_bound`: the rig's recordings, which no slider force
changes, leave less than that)."""

SLIDER_EFFECTS = {"tilt", "asymmetric_friction", "stribeck", "viscous_friction", "cable_spring",
                  "stribeck_exponential", "stribeck_gaussian", "friction_dahl", "friction_lugre", "cable_saturating"}
"""Effects that act on the slider only: recordings of the piezo rig alone cannot show them."""

@dataclass
class Candidate:
    name: str
    fit: Fit
    delta_bic: float
    n_params: int
    equivalent_to: list[str] = field(default_factory=list)
    evidence: str = ""


@dataclass
class Diagnosis:
    verdict: str
    noise_floor_m: float
    nominal: Fit
    final: Fit
    preps: list[Prepared]
    candidates: list[Candidate]
    selected: list[Candidate]
    locations: list[dict]
    patterns: list[str]
    n_eff: float
    warnings: list[str]
    discovered: "Discovery | None" = None
    """A term outside the library, looked for when the verdict is ``unexplained`` (discover.py)."""

    def as_json(self) -> dict:
        nom = self.nominal.params
        out = {
            "verdict": self.verdict,
            "noise_floor_m": self.noise_floor_m,
            "rms_nominal_m": self.nominal.rms,
            "rms_final_m": self.final.rms,
            "nominal_fit": {k: getattr(nom, k) for k in ("k", "c", "d", "mu")},
            "nominal_stderr": {k: v for k, v in self.nominal.stderr.items() if "." not in k},
            "effects": [_effect_json(c) for c in self.selected],
            "locations": self.locations,
            "patterns": self.patterns,
            "recordings": {p.name: {"setup": p.setup, "samples": len(p.x), "rms_nominal_m": self.nominal.rms_of(j),
                                    "rms_final_m": self.final.rms_of(j)} for j, p in enumerate(self.preps)},
            "candidates": [{"name": c.name, "rms_m": c.fit.rms, "delta_ic": c.delta_bic, "params": c.fit.effects.as_dict().get(c.name, {})}
                           for c in sorted(self.candidates, key=lambda c: c.delta_bic)],
            "criterion": "BIC over the effective number of independent residuals (n / autocorrelation time)",
            "n_effective": self.n_eff,
            "warnings": self.warnings,
        }
        if self.selected:
            out["final_fit"] = {k: getattr(self.final.params, k) for k in ("k", "c", "d", "mu")}
        if self.discovered is not None:
            out["discovered"] = self.discovered.as_json()
        return out


def _effect_json(c: Candidate) -> dict:
    params = c.fit.effects.as_dict()[c.name]
    stderr = {k.split(".", 1)[1]: v for k, v in c.fit.stderr.items() if k.startswith(c.name + ".")}
    return {"name": c.name, "physics": physics_of(c.name), "params": params, "stderr": stderr, "delta_ic": c.delta_bic,
            "equivalent_to": c.equivalent_to, "evidence": c.evidence, "what": LIBRARY[c.name].what}


def _floor(preps: list[Prepared]) -> float:
    num = sum((p.floor_m or 0.0) ** 2 * p.hold_samples for p in preps if p.floor_m is not None)
    den = sum(p.hold_samples for p in preps if p.floor_m is not None)
    q = max((p.quantisation_rms_m or 0.0) for p in preps)
    floor = math.sqrt(num / den) if den else 0.0
    # a noise-free interferometer still quantises the motion by count / sqrt(12)
    return max(floor, q) or 1e-9


def _wsse(f, weights) -> float:
    """Weighted sum of squares of a fit's residuals (1-D: one array per recording; planar: (n, 3))."""
    return sum(float(np.einsum("i,i->", r.ravel(), r.ravel())) * w * w for r, w in zip(f.resid, weights))


def _n_effective(f: Fit) -> float:
    """Independent residuals of a fit: n over their integrated autocorrelation time."""
    segs, a = [], 0
    for r in f.resid:
        segs.append((a, a + len(r)))
        a += len(r)
    return max(10.0, f.n / autocorr_time(np.concatenate(f.resid), segs, ACF_LAG))


def _bic(f, n_eff: float, p: int, weights) -> float:
    sse = _wsse(f, weights)
    n = f.n
    return n_eff * math.log(max(sse, 1e-300) / n) + p * math.log(n_eff)


def diagnose(recordings: list[Recording], model: PlantParams | None = None,
             progress: Callable[[str, int, int], None] | None = None,
             library: tuple[str, ...] | None = None, discover_terms: bool = True) -> Diagnosis:
    """Diagnose ``recordings`` against ``model`` (fixed M, m, g, amplifier; start for k, c, d, mu).

    ``library``: the candidate effects (default: every library member).
    ``discover_terms``: when nothing in the library explains, look for a term outside it."""
    library = tuple(LIBRARY) if library is None else tuple(library)
    # tens of thousands of tiny matrix calls: OpenBLAS threads only cost here (ident/_blas.py)
    with single_threaded_blas():
        return _diagnose(recordings, model, progress, library, discover_terms)


def _diagnose(recordings, model, progress, library, discover_terms=True) -> Diagnosis:
    model = model or PlantParams()
    warnings: list[str] = []
    preps = prepare_all(recordings)
    has_rig = any(p.setup == "piezo" for p in preps)
    has_idm = any(p.setup == "idm" for p in preps)
    steps = 2 + len(library)
    tick = (lambda what, i: progress(what, i, steps)) if progress else (lambda what, i: None)

    # 1. nominal refit: a fast start from identify, then all four jointly on everything
    tick("nominal refit", 0)
    start = model
    try:
        start = model.with_(**identify(recordings, model).params)
    except IdentificationError as exc:
        warnings.append(f"identify could not start the refit ({exc}); starting from the model")
    problem = Problem(preps)
    problem.choose_starts(start)
    nominal_free = (["k", "c", "d"] if has_rig else []) + (["mu"] if has_idm else [])
    floor = _floor(preps)
    r0 = [problem.residual(j, start, EffectSet()) for j in range(len(preps))]
    # each recording weighs the same however badly the start misses it (see fitting.fit)
    weights = [1.0 / max(float(np.sqrt(np.mean(r * r))), floor) / math.sqrt(len(r)) for r in r0]
    rig_params, nominal = _nominal_refit(problem, start, nominal_free, weights)
    restarted = own_starts(problem, nominal)
    if restarted is not nominal:  # the refitted model starts other recordings otherwise: fitted again so
        with _starts(problem, restarted.starts):
            nominal = _stamped(problem, fit(problem, restarted.params, (), nominal_free, weights=weights))
    problem.set_starts(nominal.starts)  # the candidates' fits begin from the nominal model's starts
    if not has_rig:
        warnings.append("no piezo-rig recordings: k, c, d stay at the model's values")

    # 2./3. noise floor and significance
    n_eff = _n_effective(nominal)
    locations = [loc for j, (p, r) in enumerate(zip(preps, nominal.resid))
                 if nominal.rms_of(j) > SIGNIFICANT_RATIO * floor and (loc := locate.describe(p, r, floor))]
    patterns = locate.summarize_pattern(preps, nominal.resid)
    significant = nominal.rms > SIGNIFICANT_RATIO * floor
    if not significant:
        warnings += _start_warnings(problem, nominal)
        return Diagnosis("no_discrepancy", floor, nominal, nominal, preps, [], [], [], patterns, n_eff, warnings)

    # 5. candidates, each with the nominal parameters refitted alongside
    names = [n for n in library if has_idm or n not in SLIDER_EFFECTS]  # the rig alone cannot see slider effects
    # Screening on the exact engine (creep held per tick); the forms that need the general plant
    # (5-15x slower) are fitted only when the exact members leave the data unexplained, and then
    # only as refinements of the physics the best exact members point at.
    problem.smooth_creep = False
    job = _CandidateJob(problem, rig_params, nominal.params, nominal_free, weights, has_rig, has_idm)
    fits = []
    # (a form seeded by an exact member, Effect.SEEDED_BY, is fitted after it, as a refinement)
    exact = [n for n in names if not (LIBRARY[n].GENERAL or LIBRARY[n].SEEDED_BY)]
    for i, (name, f) in enumerate(_map_candidates(job, exact)):
        tick(f"candidate {name}", 1 + i)
        fits.append((name, f))
    general = [n for n in names if n not in exact and n not in PRE_SLIDING]
    pre_sliding = [n for n in names if n in PRE_SLIDING]
    held = _held_ratio(problem, nominal, floor) if pre_sliding else 0.0
    if held > SIGNIFICANT_RATIO:
        moving = (f"at rest: the recorded slider moves by {held * floor * 1e9:.3g} nm rms ({held:.1f} noise "
                  "floors) where the refitted model holds it still")
        if (rig_held := _held_ratio(problem, nominal, floor, "piezo")) > SIGNIFICANT_RATIO and rig_held >= held:
            # the rig's slider is clamped: no contact yields there, so motion at rest it shows as
            # much as the IDM is the sensor's or the frame's, no evidence of pre-sliding
            patterns.append(f"{moving}, and the piezo rig (its slider clamped) by {rig_held * floor * 1e9:.3g} nm "
                            f"rms ({rig_held:.1f} noise floors): a vibration of the sensor or the frame (or a drift "
                            "of the drive), not a contact that yields")
            held = 0.0
        else:
            patterns.append(f"{moving}: a contact that yields before it slips (pre-sliding), or a vibration of the "
                            "slider or the sensor")
    polished: dict[int, Fit] = {}  # a candidate's fit (by identity) -> its settled form, done once
    settled_fits: set[int] = set()  # ids of fits with their creep already continuous

    def settled(f: Fit) -> Fit:
        """``f`` polished and, where it holds creep per tick (the screening's approximation),
        refitted with the creep as the continuous piezo extension it is (the general plant):
        the fit the diagnosis ends with if ``f`` is selected. Done once per fit."""
        if id(f) not in polished:
            g = _polish(problem, f, nominal_free, floor)
            if any(e.SMOOTH_DRIVE for e in g.effects.effects):
                with _continuous_creep(problem):
                    g = _polish(problem, g, nominal_free, floor, always=True)
                settled_fits.add(id(g))
            polished[id(f)] = g
        return polished[id(f)]

    def unexplained_so_far(cut: float = 0.0) -> bool:
        """Whether the best fit so far (settled) leaves more than EXPLAINED_RATIO floors and
        more than ``cut`` of the nominal rms. The screening holds creep per tick, which leaves
        more than the continuous creep it approximates: judged by what it settles to."""
        if not fits:
            return True
        return settled(_best_fit(fits, weights)).rms > max(EXPLAINED_RATIO * floor, cut * nominal.rms)

    if (general or pre_sliding) and fits:
        # the general forms only when the exact members leave something unexplained (their best polished)
        if not unexplained_so_far():
            general, pre_sliding = [], []
        else:  # a refinement of the physics the exact members point at (or of one they lack)
            general = _refinements(general, fits, weights)
        job.seeds = {n: [f] + ([polished[id(f)]] if id(f) in polished else []) for n, f in fits}
    if held > SIGNIFICANT_RATIO:  # the slider yields at rest: pre-sliding is tried with the rest
        general, pre_sliding = general + pre_sliding, []
    for i, (name, f) in enumerate(_map_candidates(job, general)):
        tick(f"candidate {name}", 1 + len(exact) + i)
        fits.append((name, f))
    # last, when no single effect so far would explain: a contact too stiff to show its yield at
    # rest (a near miss, or a second effect, is left to the forward selection: no stiff fits there);
    # not when the rig recordings, which no force on the slider changes, leave more than an
    # explanation may under every model so far (then no slider effect can explain, alone or
    # added to those: _rig_bound)
    if pre_sliding and unexplained_so_far(EXPLAINED_CUT) and \
            _rig_bound(problem, nominal.params, fits) <= max(EXPLAINED_RATIO * floor, EXPLAINED_CUT * nominal.rms):
        for i, (name, f) in enumerate(_map_candidates(job, pre_sliding)):
            tick(f"candidate {name}", 1 + len(exact) + len(general) + i)
            fits.append((name, f))
    # The residuals' correlation time is that of the noise plus what a model leaves: measured on
    # the nominal model's residual, a smooth misfit counts as a few dozen points and no
    # explanation can ever be significant. It is measured on the best fit's residual instead
    # (the model closest to the data), the same n_eff for every model compared.
    if fits:
        n_eff = max(n_eff, _n_effective(_best_fit(fits, weights)))
    bic0 = _bic(nominal, n_eff, len(nominal_free), weights)
    candidates = [Candidate(name, f, _bic(f, n_eff, len(f.free), weights) - bic0, len(f.free) - len(nominal_free))
                  for name, f in fits]

    # 6. selection and equivalence
    tick("selection", steps - 1)
    # ranked by the criterion the fits minimise (the weighted cost, through BIC)
    ranked = sorted(candidates, key=lambda c: c.delta_bic)
    best = first_selection(ranked, nominal, weights)
    selected: list[Candidate] = []
    if best is not None:
        best = settle_named(best, ranked, settled, floor)
        best.evidence = _evidence(best, nominal, floor)
        selected = [best]
    final = best.fit if selected else nominal
    # 7. forward selection of a second and third effect (shared with the planar stage)
    final = forward_selection(selected, final, ranked, floor,
                              _Selection1D(problem, nominal_free, weights, n_eff, floor))
    if selected and any(e.SMOOTH_DRIVE for e in final.effects.effects) and id(final) not in settled_fits:
        with _continuous_creep(problem):
            final = _polish(problem, final, nominal_free, floor, always=True)
        for c in selected:
            c.fit = final
    explained = bool(selected) and (final.rms <= EXPLAINED_RATIO * floor or final.rms <= EXPLAINED_CUT * nominal.rms)
    verdict = "explained" if explained else "unexplained"
    if not explained and selected:
        warnings.append(f"best partial explanation: {' + '.join(c.name for c in selected)} cuts the rms "
                        f"{nominal.rms * 1e9:.3g} -> {final.rms * 1e9:.3g} nm, not enough to call it explained")
        selected = []
        final = nominal
    warnings += _start_warnings(problem, final)
    discovered = None
    if verdict == "unexplained" and discover_terms:
        # 8. nothing in the library explains: look for the missing term itself (discover.py)
        tick("discovery", steps - 1)
        from idmbench.diagnose.discover import discover

        with _starts(problem, nominal.starts):
            discovered = discover(preps, nominal.params, weights, floor, prefixes=list(problem.prefix))
    return Diagnosis(verdict, floor, nominal, final, preps, candidates, selected, locations, patterns, n_eff, warnings,
                     discovered)


def _best_fit(fits: list[tuple[str, Fit]], weights) -> Fit | None:
    """The fit of least weighted cost among (name, fit) pairs; None when there are none."""
    return min((f for _, f in fits), key=lambda f: _wsse(f, weights)) if fits else None


def _held_ratio(problem: Problem, nominal: Fit, floor: float, setup: str = "idm") -> float:
    """How much the recordings of ``setup`` move where the refitted nominal model holds them at
    rest (locate.held_motion), rms over their held stretches, in noise floors; 0 without any.
    "idm": the recorded slider; "piezo": the rig, whose slider is clamped, so its motion at
    rest is the sensor's or the frame's (or the drive's), never a contact's."""
    sse, n = 0.0, 0
    for j, p in enumerate(problem.preps):
        if p.setup == setup:
            s, k = locate.held_motion(p.x, problem.simulate(j, nominal.params, EffectSet()))
            sse, n = sse + s, n + k
    return math.sqrt(sse / n) / floor if n else 0.0


RIG_BOUND_CHOICES = 4
"""_rig_bound fits the rig from every combination of the starts its recordings have to choose
(2^n fits): above this many such recordings (the characterisation plan has 4) it shows no
bound (0) and the pre-sliding fits run as they would without it."""


def _rig_bound(problem: Problem, params: PlantParams, fits: list[tuple[str, Fit]] = ()) -> float:
    """The least rms over all recordings (m) that a slider effect, alone or added to one of
    ``fits``, can reach: what the piezo rig's recordings (their slider clamped: no force on it
    moves them) leave, the IDM recordings counted as fitted exactly. Alone: the rig at its best
    k, c, d (fitted on the rig alone, unweighted, d solved: fitting.fit's project_d) from
    ``params``, each recording from whichever start (Problem.starts) suits it, a strict bound
    to the fit's convergence; added to a fit (name, Fit) on every recording: what that fit's
    own model leaves on the rig (a slider effect fitted with it changes the rig's share only
    through the trade of k, c, d and a drive effect between the rig and the IDM recordings).
    0 without rig recordings, or with more than RIG_BOUND_CHOICES of them whose start is to choose."""
    rig, _ = _rig_and_idm(problem)
    choices = [j for j in rig if problem.preps[j].v[0] != 0]  # those with a start to choose
    if not rig or len(choices) > RIG_BOUND_CHOICES:
        return 0.0
    best = math.inf
    for flags in product((False, True), repeat=len(choices)):
        starts = list(problem.starts)
        for j, s in zip(choices, flags):
            starts[j] = s
        with _starts(problem, tuple(starts)):
            # uniform weights in 1/nm: the unweighted least squares, scaled as the fits' costs are
            f = fit(problem, params, (), ["k", "c", "d"], recs=rig, weights=[1e9] * len(problem.preps),
                    stderr=False, project_d=True)
        best = min(best, sum(float(r @ r) for r in f.resid))
    for _, f in fits:
        best = min(best, sum(float(f.resid[j] @ f.resid[j]) for j in rig))
    return math.sqrt(best / sum(len(p.x) for p in problem.preps))


REFINED_FAMILIES = 3
"""The general-plant forms of the physics of this many best exact candidates are fitted."""


def _refinements(names: list[str], fits: list[tuple[str, Fit]], weights) -> list[str]:
    """The general-plant forms (refinements: a Stribeck curve of the static/kinetic split, a
    saturating cable of the linear one, ...) of the physics the REFINED_FAMILIES best exact fits
    describe (weighted cost), and the forms of a physics no exact member has."""
    families: list[str] = []
    for n, _ in sorted(fits, key=lambda nf: _wsse(nf[1], weights)):
        if physics_of(n) not in families:
            families.append(physics_of(n))
    exact = set(families)
    top = set(families[:REFINED_FAMILIES])
    return [n for n in names if physics_of(n) in top or physics_of(n) not in exact]


def _polish(problem: Problem, f: Fit, nominal_free: list[str], floor: float, always: bool = False) -> Fit:
    """The selected model refitted with each recording weighted by 1 / its rms under this model.

    The candidates are fitted and compared with the weights of the nominal model (1 / its rms
    per recording), which makes a recording the nominal model missed by microns count little:
    the fit then stops at tens of nm on it although the effect explains it to the noise. Here
    the weights are the selected model's own (never below the noise floor), so every recording
    counts by how far it still is from the noise. Kept only if the rms drops. Each recording's
    start is first chosen for this model (:func:`own_starts`); a fit re-scored with new starts
    (no standard errors: never fitted with them) is always refitted, and the refit kept."""
    f = own_starts(problem, f)
    restarted = not f.stderr  # re-scored with other starts (own_starts): never fitted with them
    if f.rms <= SIGNIFICANT_RATIO * floor and not (always or restarted):
        return f
    w = [1.0 / max(f.rms_of(j), floor) / math.sqrt(len(r)) for j, r in enumerate(f.resid)]
    with _starts(problem, f.starts):
        g = _stamped(problem, fit(problem, f.params, f.effects.effects, nominal_free, weights=w))
    return g if g.rms < f.rms or always or restarted else f


@contextmanager
def _continuous_creep(problem: Problem):
    """The problem simulating creep as the continuous piezo extension it is (the general plant),
    not held per tick as the screening does; restored after."""
    problem.smooth_creep = True
    try:
        yield problem
    finally:
        problem.smooth_creep = False


@contextmanager
def _starts(problem: Problem, starts: tuple[bool, ...]):
    """The problem simulating from ``starts`` (Problem.starts; empty: as it is), restored after."""
    before = problem.starts
    if starts:
        problem.set_starts(starts)
    try:
        yield problem
    finally:
        problem.set_starts(before)


def _stamped(problem: Problem, f: Fit) -> Fit:
    """``f`` marked with the problem's starts it was fitted with."""
    f.starts = problem.starts
    return f


def own_starts(problem: Problem, f: Fit) -> Fit:
    """``f`` with each recording's start (at rest at 0 V, a step at t = 0, or at rest at its
    first voltage: Problem.choose_starts) chosen by f's own model, not by the model the fit
    began with: through a slew limit the step from 0 V is a ramp the recording shows, which
    the nominal model, stepping at once, fits worse than a start at rest. Where the choice
    changes, the same parameters re-scored with the new starts (every changed recording's
    residual smaller), without standard errors: :func:`_polish` refits such a fit (the
    selected ones), so a candidate costs only a simulation of each recording that starts
    above 0 V."""
    with _starts(problem, f.starts):
        f = _stamped(problem, f)
        problem.choose_starts(f.params, f.effects)
        if problem.starts == f.starts:
            return f
        resid = [problem.residual(j, f.params, f.effects) for j in range(len(problem.preps))]
        return replace(f, resid=resid, stderr={}, starts=problem.starts)


def _start_warnings(problem: Problem, f: Fit) -> list[str]:
    """One line per recording the model ``f`` simulates from rest at a drive above 0 V."""
    return [f"{p.name}: the drive starts at {p.v[0]:g} V; simulated from {s}"
            for p, s in zip(problem.preps, problem.describe_starts(f.starts)) if s != "rest at 0 V"]


def _family(name: str) -> str:
    return "constant force" if name in SAME_FORCE else physics_of(name)


def first_selection(ranked: list[Candidate], nominal, weights) -> Candidate | None:
    """The best candidate (``ranked`` by delta BIC) if it is strong evidence (delta BIC below
    MIN_DELTA_BIC) and cuts the nominal rms by 10 %, its equivalent explanations named (as good a
    fit, weighted and plain rms, and no strong evidence against them); else None. Shared by the
    1-D and the planar diagnosis."""
    best = ranked[0] if ranked else None
    if best is None or best.delta_bic >= MIN_DELTA_BIC or best.fit.rms >= 0.9 * nominal.rms:
        return None
    wsse = {c.name: _wsse(c.fit, weights) for c in ranked}
    best.equivalent_to = [c.name for c in ranked[1:] if wsse[c.name] <= wsse[best.name] * (1 + EQUIVALENT_RMS) ** 2
                          and c.delta_bic - best.delta_bic < -MIN_DELTA_BIC
                          and c.fit.rms <= best.fit.rms * (1 + EQUIVALENT_RMS)]
    return best


def settle_named(best: Candidate, ranked: list[Candidate], settled: Callable[[Fit], Fit],
                 floor: float) -> Candidate:
    """The candidate to name among ``best`` and its equivalents, its fit settled (``settled``).

    The candidates are ranked at the nominal model's weights, under which a recording that
    model missed by microns hardly counts: two forms, one leaving nanometres on those
    recordings and one tens of nanometres, tie there, and BIC then names the one with fewer
    parameters. So when ``best`` settles above EXPLAINED_RATIO noise floors, each equivalent
    whose own fit is closer to the recordings (plain rms) than that is settled too, and the
    one that settles lowest is named; the others stay its equivalents only if they settle as
    low (EQUIVALENT_RMS). Costs nothing when ``best`` settles to the noise."""
    best.fit = settled(best.fit)
    if best.fit.rms <= EXPLAINED_RATIO * floor:
        return best
    group = [best] + [c for c in ranked if c.name in best.equivalent_to and c.fit.rms < best.fit.rms]
    if len(group) == 1:
        return best
    for c in group[1:]:
        c.fit = settled(c.fit)
    named = min(group, key=lambda c: c.fit.rms)
    if named is best:
        return best
    named.equivalent_to = [c.name for c in group if c is not named and c.fit.rms <= named.fit.rms * (1 + EQUIVALENT_RMS)]
    return named


class SelectionSpace(Protocol):
    """What the forward selection needs of a stage's fits (1-D: :class:`_Selection1D`; planar:
    ``planar._PlanarSelection``). A fit has ``rms``, ``resid`` and ``free``."""

    def joint_fits(self, current, tries: list[Candidate], screened: dict) -> dict:
        """name -> the current selection plus that candidate, everything refitted jointly (from
        its screening in ``screened`` where there is one, else from its own single fit).

        Optional: ``screen(current, pool) -> {name: fit}``, each candidate's own parameters
        fitted from ``current`` (the rest held), its BIC counting every free parameter of the
        joint model; ``richer(name) -> [names]``, the candidates nesting ``name``, and
        ``replaced(current, name, richer: Candidate) -> fit``, ``current`` with ``name``
        replaced by ``richer``, refitted (forward_selection)."""

    def bic(self, f) -> float:
        """The fit's BIC (the same effective number of residuals for every model compared)."""

    def polish(self, f):
        """The accepted joint fit refined (or returned as it is)."""

    def family(self, name: str) -> str:
        """Candidates of one family are never selected together."""

    def conflict(self, a: str, b: str) -> bool:
        """True when two effects cannot be combined."""

    def evidence(self, c: Candidate, before) -> str:
        """One line: what adding ``c`` did to the fit ``before``."""


def forward_selection(selected: list[Candidate], final, ranked: list[Candidate], floor: float,
                      space: SelectionSpace):
    """Forward selection after the first effect: while what is left is above the noise (EXPLAINED_RATIO
    floors), try the ADD_TRIES most promising remaining candidates of other families, each jointly
    with the selected ones and the nominal parameters refitted, and add the best if it is strong
    evidence (delta BIC below MIN_DELTA_BIC against the current selection) and cuts the rms by
    10 %; at most MAX_EFFECTS. ``selected`` is extended in place (every member's fit set to the
    joint one); returns the final fit.

    Which candidates are tried: a second effect under a dominant first one can be no evidence
    from the nominal model (a cable under a per-actuator mismatch: its own fit from the nominal
    bends into the mismatch's imprint, delta BIC +4.7) yet strong evidence once the first is in.
    So where the stage screens (``space.screen``: each remaining candidate's own parameters
    fitted from the current joint fit, the rest held), a candidate is tried when its single fit
    from the nominal model or its screening from the current fit is strong evidence, the
    screened ones ranked by the screening; the joint fits start from the screenings. Without a
    screening (1-D), the single fits from the nominal model rank and filter as before.

    After each addition, a selected effect named over a richer equivalent that nests it
    (``space.richer``: a cable nests the tilt, its stiffness at zero) is tried replaced by that
    richer one: alone the data could not tell the extra parameter, next to another effect they
    may; replaced on strong evidence (delta BIC below MIN_DELTA_BIC), and what it replaced
    (and its family) is not added back."""
    out: set[str] = set()  # names replaced by richer ones, and their families
    while selected and final.rms > EXPLAINED_RATIO * floor and len(selected) < MAX_EFFECTS:
        taken = {space.family(c.name) for c in selected} | {n for c in selected for n in c.equivalent_to} | out
        names = {c.name for c in selected}
        pool = [c for c in ranked if space.family(c.name) not in taken and c.name not in taken
                and not any(space.conflict(c.name, n) for n in names)]
        bic_now = space.bic(final)
        screen = getattr(space, "screen", None)
        screened = screen(final, pool) if screen is not None and pool else {}
        gain = {n: space.bic(f) - bic_now for n, f in screened.items()}
        tries = [c for c in pool if c.delta_bic < MIN_DELTA_BIC or gain.get(c.name, math.inf) < MIN_DELTA_BIC]
        if gain:  # the screened ones first, best screening first (stable: the rest in ranked order)
            tries.sort(key=lambda c: gain.get(c.name, math.inf))
        tries = tries[:ADD_TRIES]
        if not tries:
            break
        fits = space.joint_fits(final, tries, screened)
        best = min(tries, key=lambda c: space.bic(fits[c.name]))
        joint = fits[best.name]
        dbic = space.bic(joint) - bic_now
        if dbic >= MIN_DELTA_BIC or joint.rms >= 0.9 * final.rms:
            break
        joint = space.polish(joint)
        added = Candidate(best.name, joint, dbic, best.n_params)
        for c in selected:
            c.fit = joint
        added.evidence = (f"added to {', '.join(c.name for c in selected)} (all refitted jointly): "
                          f"{space.evidence(added, final)}")
        if best.name in gain:
            added.evidence += f" (screened from the current fit first: delta BIC {gain[best.name]:.1f})"
        selected.append(added)
        final = _richer_in_place(selected, joint, ranked, floor, space, out)
    return final


def _richer_in_place(selected: list[Candidate], final, ranked: list[Candidate], floor: float,
                     space: SelectionSpace, out: set[str]):
    """``selected`` with each member named over a richer equivalent nesting it replaced by that
    one where, jointly refitted with the others, it is strong evidence (forward_selection);
    ``out`` gets what was replaced and its family. Returns the final fit."""
    richer = getattr(space, "richer", None)
    if richer is None:
        return final
    by = {c.name: c for c in ranked}
    for i, c in enumerate(list(selected)):
        if final.rms <= EXPLAINED_RATIO * floor:
            break
        for r in richer(c.name):
            if r not in c.equivalent_to or r not in by:
                continue
            f = space.replaced(final, c.name, by[r])
            dbic = space.bic(f) - space.bic(final)
            if dbic >= MIN_DELTA_BIC:
                continue
            f = space.polish(f)
            new = Candidate(r, f, dbic, by[r].n_params)
            new.evidence = (f"in place of {c.name} (nested in it, as good alone), with "
                            f"{', '.join(s.name for s in selected if s is not c)} (all refitted jointly): "
                            f"{space.evidence(new, final)}")
            out |= {c.name, space.family(c.name)}
            selected[i] = new
            for s in selected:
                s.fit = f
            final = f
            break
    return final


@dataclass
class _Selection1D:
    """The 1-D stage's fits for :func:`forward_selection`."""

    problem: Problem
    nominal_free: list[str]
    weights: list[float]
    n_eff: float
    floor: float

    def joint_fits(self, current: Fit, tries: list[Candidate], screened: dict | None = None) -> dict[str, Fit]:
        # (no screening in 1-D: ``screen`` is not provided, the single fits rank the tries)
        job = _AddJob(self.problem, current.params, tuple(current.effects.effects), self.nominal_free, self.weights,
                      {c.name: c.fit.effects.effects[0] for c in tries}, current.starts)
        return dict(_map_candidates(job, [c.name for c in tries]))

    def bic(self, f: Fit) -> float:
        return _bic(f, self.n_eff, len(f.free), self.weights)

    def polish(self, f: Fit) -> Fit:
        return _polish(self.problem, f, self.nominal_free, self.floor)

    def family(self, name: str) -> str:
        return _family(name)

    def conflict(self, a: str, b: str) -> bool:
        return conflict(a, b)

    def evidence(self, c: Candidate, before: Fit) -> str:
        return _evidence(c, before, self.floor)


@dataclass
class _AddJob:
    problem: Problem
    params: PlantParams
    base: tuple[Effect, ...]
    nominal_free: list[str]
    weights: list[float]
    starts: dict[str, Effect] = field(default_factory=dict)
    base_starts: tuple[bool, ...] = ()
    """The current joint fit's Problem.starts."""

    def __call__(self, name: str) -> tuple[str, Fit]:
        with single_threaded_blas(), _starts(self.problem, self.base_starts):
            f = _stamped(self.problem, fit(self.problem, self.params, self.base + (self.starts[name],),
                                           self.nominal_free, weights=self.weights))
            return name, own_starts(self.problem, f)


def _rig_and_idm(problem: Problem) -> tuple[list[int], list[int]]:
    rig = [j for j, p in enumerate(problem.preps) if p.setup == "piezo"]
    return rig, [j for j, p in enumerate(problem.preps) if p.setup == "idm"]


def _nominal_refit(problem: Problem, start: PlantParams, free: list[str], weights) -> tuple[PlantParams, Fit]:
    """k, c, d on the rig alone, mu profiled on the IDM runs, then all jointly (search.py); the
    joint fit starts from whichever of that and identify's values costs less. Returns the rig
    stage's parameters (unbiased by any force on the slider) and the joint fit."""
    rig, idm = _rig_and_idm(problem)
    p = start
    if rig:
        p = fit(problem, start, (), ["k", "c", "d"], recs=rig, weights=weights).params
    rig_params = p
    if idm:
        p, _ = search.profile_mu(problem, p, EffectSet(), weights, idm)
    if search.cost(problem, start, EffectSet(), weights) < search.cost(problem, p, EffectSet(), weights):
        p = start
    return rig_params, _stamped(problem, fit(problem, p, (), free, weights=weights))


def _kcd(p: PlantParams) -> tuple[float, float, float]:
    return p.k, p.c, p.d


@dataclass
class _CandidateJob:
    problem: Problem
    rig_params: PlantParams
    refit: PlantParams
    nominal_free: list[str]
    weights: list[float]
    has_rig: bool
    has_idm: bool
    seeds: dict[str, list[Fit]] = field(default_factory=dict)
    """The exact members' fits (and polish), by name: the starts of the forms they seed."""

    def __call__(self, name: str) -> tuple[str, Fit]:
        """Fit one candidate with the nominal parameters free alongside, from the best of its
        global stage's starts (search.py), never from the nominal refit alone, which may have
        bent k, c, mu far to absorb what this effect explains."""
        with single_threaded_blas():
            pr, w = self.problem, self.weights
            rig, idm = _rig_and_idm(pr)
            seeds = self.seeds.get(LIBRARY[name].SEEDED_BY, [])
            if seeds:  # a form refining an exact member: from that member's fits (Effect.SEEDED_BY)
                starts = [(search.cost(pr, s.params, EffectSet((e,)), w), s.params, e)
                          for s in seeds for e in LIBRARY[name].seeded_starts(s.effects.effects[0])]
            elif name in SLIDER_EFFECTS:
                # the rig's share of the cost does not depend on a slider effect: add it per k, c, d set
                rig_cost = {_kcd(q): search.cost(pr, q, EffectSet(), w, rig) for q in (self.rig_params, self.refit)}
                starts = [(c + rig_cost[_kcd(p)], p, e) for c, p, e in
                          search.slider_starts(pr, name, self.rig_params, self.refit, w, idm)]
            elif self.has_rig:
                starts = [_drive_effect_start(pr, self.rig_params, name, w, rig, idm)]
            else:
                starts = [(search.cost(pr, self.refit, EffectSet((e,)), w), self.refit, e)
                          for e in search.grid_effects(name)]
            # the neutral effect at the nominal refit: the fit never starts worse than the nominal model
            neutral = LIBRARY[name]()
            starts.append((search.cost(pr, self.refit, EffectSet((neutral,)), w), self.refit, neutral))
            starts.sort(key=lambda s: s[0])
            best = None
            for _, p0, effect in starts[:search.KEEP_STARTS]:
                f = fit(pr, p0, (effect,), self.nominal_free, weights=w)
                if best is None or _wsse(f, w) < _wsse(best, w):
                    best = f
            return name, own_starts(pr, _stamped(pr, best))


_JOB: Callable[[str], tuple[str, Fit]] | None = None


def _run_inherited(name: str) -> tuple[str, Fit]:
    from idmbench.diagnose import fitting

    fitting.PARALLEL = False  # a forked worker: no OpenMP threads (not fork-safe), the pool has the cores
    return _JOB(name)


def workers() -> int:
    """Processes for the candidate fits: IDMBENCH_WORKERS, else one per core (at most 4)."""
    env = os.environ.get("IDMBENCH_WORKERS")
    if env and env.isdigit() and int(env) >= 1:
        return int(env)
    return max(1, min(4, os.cpu_count() or 1))


def _map_candidates(job: Callable[[str], tuple[str, Fit]], names: list[str]):
    """The candidates' fits, in order; in parallel processes (fork) when there are cores for it.

    The fits are independent and each takes seconds, so on the 2-core bench PC this halves the
    wall time. Forked workers inherit the prepared recordings (nothing is pickled on the way in).
    """
    global _JOB
    n = min(workers(), len(names))
    if n <= 1 or "fork" not in mp.get_all_start_methods():
        yield from map(job, names)
        return
    _JOB = job
    try:
        with ProcessPoolExecutor(max_workers=n, mp_context=mp.get_context("fork")) as pool:
            # the longest first (the most effect parameters: the largest grids), so that no worker
            # is left alone with a long fit at the end; yielded in the order asked
            futures = {name: pool.submit(_run_inherited, name) for name in sorted(names, key=_expected_cost)}
            for name in names:
                yield futures[name].result()
    finally:
        _JOB = None


def _expected_cost(name: str) -> int:
    """Sort key, longest fits first: the candidate's number of effect parameters (descending)."""
    return -len(LIBRARY[name]().params) if name in LIBRARY else 0


def _drive_effect_start(problem: Problem, params: PlantParams, name: str, weights, rig: list[int],
                        idm: list[int]) -> tuple[float, PlantParams, Effect]:
    """A drive effect also bends what the rig gives for k, c, d: fit it with them on the rig
    recordings alone from every grid start (the rig is linear and quick to simulate; d, a gain
    of the rig's positions, solved in closed form: fitting.fit's project_d), then
    profile mu on the IDM recordings for the winner. Returns (cost on all, params, effect)."""
    best = None
    grid = search.grid_effects(name)
    # the neutral effect among the starts: an effect the rig lacks is then fitted from where it
    # ends (k, c alone move; from a grid value, the neutral value on its bound is only
    # approached by halving the distance per iteration) and agreed with by the next start
    if (neutral := LIBRARY[name]()) not in grid:
        grid.append(neutral)
    # prescreened at the rig's k, c (one simulation each, d solved: search.rig_cost), fitted best first
    grid.sort(key=lambda e: search.rig_cost(problem, params, EffectSet((e,)), weights, rig))
    for effect in grid[:search.RIG_FITS]:
        f = fit(problem, params, (effect,), ["k", "c", "d"], recs=rig, weights=weights, max_nfev=30, stderr=False,
                project_d=True, ftol=search.RIG_FTOL)
        c = sum(float(np.sum((weights[j] * r) ** 2)) for j, r in zip(rig, f.resid))
        again = best is not None and abs(c - best[0]) <= search.RIG_AGREE * min(c, best[0])
        if best is None or c < best[0]:
            best = (c, f)
        if again:  # a second start ended at the best minimum: the others would too
            break
    rig_cost, f = best
    p0, effect = f.params, f.effects.effects[0]
    if not idm:
        return rig_cost, p0, effect
    p0, idm_cost = search.profile_mu(problem, p0, EffectSet((effect,)), weights, idm)
    return rig_cost + idm_cost, p0, effect


def _evidence(c: Candidate, nominal: Fit, floor: float) -> str:
    params = ", ".join(f"{k} = {v:.4g}" for k, v in c.fit.effects.as_dict()[c.name].items())
    forms = next(e for e in c.fit.effects.effects if e.name == c.name).other_forms()
    params += f"; {forms}" if forms else ""
    worst = sorted(range(len(nominal.resid)), key=lambda j: -nominal.rms_of(j))[:3]
    gains = ", ".join(f"{nominal.rms_of(j) * 1e9:.3g} -> {c.fit.rms_of(j) * 1e9:.3g} nm" for j in worst)
    return (f"{LIBRARY[c.name].what} ({params}) cuts the rms {nominal.rms * 1e9:.3g} -> {c.fit.rms * 1e9:.3g} nm "
            f"(noise floor {floor * 1e9:.3g} nm; the worst recordings {gains}); delta BIC {c.delta_bic:.1f}")
