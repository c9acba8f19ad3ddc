"""The closed-loop move controller: per tick, laser word in, DA code out (pure, deterministic).

The interrupt service routine of the DSP, once per tick (50 us)::

    word = read_laser()                 # sample-and-hold, 32-bit HP10885A word
    if not valid(word): da(0); stop     # the MSB check: a laser fault ends the move at 0 V
    da(ctl.code())                      # the code decided before this tick (jitter-free output)
    ctl.update(word)                    # then the controller sees this tick's word

The controller works in **segments**: a run of DA codes fixed at its start (a step and its
settling wait, one coarse cycle, or a measuring block at rest), with a decision at its end from
the words read during it. Nothing a word says changes the codes of the segment it falls in (a
laser fault aside, which stops everything), so a segment can be run tick by tick or in chunks of
any size with exactly the same result: :meth:`pending` gives the codes still to come,
:meth:`update_words` takes their words (any prefix of them).

States (docs/closed-loop.md), each with the tick it began (``transitions``):

* ``MOVING``: out of the window, stepping toward the target (coarse cycles, then single steps);
* ``IN_WINDOW``: the measured error is within the tolerance; the dwell is running;
* ``SETTLED``: in the window for the whole dwell (only then: never "reached" before settled);
* ``HOLDING``: after settling, drift took the slider out of the window (or back in, dwell not
  yet over): the controller corrects with single steps;
* ``FAILED``: ``TIMEOUT`` (not settled in time), ``NO_MOTION`` (steps that do not move the
  slider), ``LASER_FAULT`` (invalid word), ``ABORTED`` (host Stop). The drive is at 0 V.

The move ends (``finished``) when it failed, or ``hold_ticks`` after it first settled.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
import numpy as np

from idmbench.control.stepmap import StepTables
from idmbench.control.steps import MAX_SHAPER_HALF_TICKS, coarse_cycle, single_step
from idmbench.model.sensor import decode_words
from idmbench.protocol.messages import MoveFail, MoveState

COARSE_ENTRY_STEPS = 3.0  # coarse cycles when the error exceeds this many full single steps
COARSE_STOP_CYCLES = 2.2  # ... until this many cycles of progress away (the last reading of a cycle lags
# its fast edge, and the slider coasts on: about 1.7 cycles of progress after the last reading)
COARSE_CHECK_CYCLES = 10  # coarse: compare the progress of this many cycles with single steps
SHORT_STEP_FRACTION = 0.1  # a step that moved less than this of its prediction halves the gain
NO_MOTION_FRACTION = 0.02  # a step that moved less than this of what the map predicts is dead
DEAD_STEPS = 8  # ... this many in a row: no motion
MIN_PREDICTED_COUNTS = 10.0  # steps the map predicts smaller than this do not count as dead
MIN_ADAPT_COUNTS = 1.0  # ... nor, below this, adapt the gain (a reading is good to about 0.1 count)
GAIN_LIMITS = (0.02, 4.0)
WINDOW_EXIT_READINGS = 4
SHAPED_SWITCH = 0.8  # a direction's plain steps give way to the shaped ones when, as measured, they make
# less than this share of the shaped steps' speed (< 1: at nominal both are about as fast)


FailReason = MoveFail  # the protocol's enums are the controller's states, one definition


@dataclass(frozen=True)
class MoveConfig:
    """One closed-loop move, in the device's units (laser counts, ticks, DA codes).

    Attributes
    ----------
    target_counts : target position, laser counts (may be fractional: positions are averaged)
    tol_counts : half-width of the window around the target, counts (>= 1)
    dwell_ticks : ticks inside the window before the move counts as settled
    timeout_ticks : the move fails if not settled within this many ticks
    hold_ticks : ticks to keep holding after it first settled (0: end when settled)
    max_code : largest DA code of any step (maximum amplitude)
    period_ticks : ticks of one step period (the step frequency)
    settle_ticks : ticks at rest after a step before its result is read (and at a backward peak)
    average_ticks : ticks averaged per position reading
    shaper_half_ticks : ZVD spacing of the shaped steps (half the ringing period measured on the
        bench, ticks), used where the tables have shaped steps and the plain ones fall short
        (idmbench/control/steps.py); 0: plain steps only
    """

    target_counts: float
    tol_counts: float
    dwell_ticks: int
    timeout_ticks: int
    hold_ticks: int = 0
    max_code: int = 255
    period_ticks: int = 40
    settle_ticks: int = 40
    average_ticks: int = 32
    shaper_half_ticks: int = 0

    def validate(self) -> "MoveConfig":
        """Raise ValueError (one sentence) for a move that cannot be run."""
        if not math.isfinite(self.target_counts):
            raise ValueError("target is not a finite number")
        if not (math.isfinite(self.tol_counts) and self.tol_counts >= 1.0):
            raise ValueError(f"tolerance {self.tol_counts:g} counts is below one laser count")
        check_ticks_and_code(self)
        if not 0 <= int(self.shaper_half_ticks) <= MAX_SHAPER_HALF_TICKS:
            raise ValueError(f"shaper_half_ticks {self.shaper_half_ticks} outside 0..{MAX_SHAPER_HALF_TICKS}")
        return self


def check_ticks_and_code(cfg) -> None:
    """Raise ValueError (one sentence) for times (ticks) or a largest DA code no move can run with.

    The checks every move's config shares (the 1-D :class:`MoveConfig`, the planar one): its
    ``dwell_ticks``, ``timeout_ticks``, ``hold_ticks``, ``settle_ticks``, ``average_ticks``,
    ``period_ticks`` and ``max_code``."""
    for name in ("dwell_ticks", "timeout_ticks", "hold_ticks", "settle_ticks", "average_ticks", "period_ticks"):
        if int(getattr(cfg, name)) < 0:
            raise ValueError(f"{name} must be >= 0")
    if cfg.timeout_ticks < 1 or cfg.average_ticks < 1 or cfg.period_ticks < 8:
        raise ValueError("timeout and average_ticks must be >= 1 tick, period_ticks >= 8")
    if not 1 <= int(cfg.max_code) <= 255:
        raise ValueError(f"max_code {cfg.max_code} outside 1..255")


def adapted_gain(g: float, ratio: float, weight: float = 0.5) -> float:
    """The gain after a step made with gain ``g`` moved ``ratio`` of what it predicted: halved if
    the step fell short (below SHORT_STEP_FRACTION) or went the wrong way, else moved ``weight`` of
    the way to the measured ``g * ratio``; within GAIN_LIMITS."""
    lo, hi = GAIN_LIMITS
    if ratio < SHORT_STEP_FRACTION:
        return max(lo, 0.5 * g)
    return min(hi, max(lo, (1 - weight) * g + weight * g * ratio))


@dataclass
class _Segment:
    kind: str  # "measure" | "step" | "coarse"
    codes: np.ndarray
    measure_from: int  # words at this index and later are averaged for the decision


class SegmentedMove:
    """What every closed-loop move shares, whatever its axes (the 1-D slider, the planar plate).

    The tick interface and its exact chunked form (segments of fixed codes, a decision at each
    segment's end from the mean of its reading words), the states with the tick each began, the
    window with its dwell and hold, and the failures. ``width`` is the number of laser axes and DA
    channels (1: words and codes are (n,); 3: (n, 3), an invalid word on any axis is a laser
    fault). A subclass decides the steps: :meth:`_decide` at each segment's end, using
    :meth:`_arrive` for the window logic.

    ``cfg`` needs ``dwell_ticks``, ``timeout_ticks``, ``hold_ticks``, ``settle_ticks``, ``average_ticks``.
    """

    width = 1

    def __init__(self, cfg):
        self.cfg = cfg.validate()
        self.tick = 0
        self.state = MoveState.MOVING
        self.state_tick = 0
        self.reason = FailReason.NONE
        self.transitions: list[tuple[str, int]] = [(self.state.name.lower(), 0)]
        self.finished = False
        self.steps = 0
        self.settled_tick = -1
        self.window_tick = -1  # start of the current stretch inside the window
        self._recent: list = []  # the last readings' errors, for leaving the window
        self._dead = 0  # steps in a row that did not move (no motion)

    # -- the per-tick interface ---------------------------------------------------------------
    def code(self):
        """DA code to hold over the current tick (0 once finished); a row of ``width`` codes if > 1."""
        if self.width == 1:
            return 0 if self.finished else int(self._seg.codes[self._pos])
        return np.zeros(self.width, np.uint8) if self.finished else self._seg.codes[self._pos]

    def update(self, word) -> None:
        """The laser word(s) read at the current tick; advances one tick."""
        self.update_words(np.asarray([word], dtype=np.uint32))

    # -- the same, chunked ------------------------------------------------------------------------
    def pending(self) -> np.ndarray:
        """DA codes of the ticks up to the next decision, fixed whatever is read meanwhile."""
        if self.finished:
            return np.zeros((0,) if self.width == 1 else (0, self.width), np.uint8)
        return self._seg.codes[self._pos :]

    def update_words(self, words: np.ndarray) -> int:
        """Words of the next ``len(words)`` ticks (at most ``len(pending())``); returns how many were
        taken: all, or those before the first invalid word (which fails the move: laser fault)."""
        words = np.asarray(words, dtype=np.uint32)
        if self.finished or len(words) == 0:
            return 0
        if len(words) > len(self._seg.codes) - self._pos:
            raise ValueError("more words than ticks before the next decision")
        counts, valid = decode_words(words)
        if valid.ndim > 1:
            valid = valid.all(axis=1)
        n_ok = len(words) if valid.all() else int(np.argmin(valid))
        seg, p = self._seg, self._pos
        lo = max(0, seg.measure_from - p)
        if n_ok > lo:
            if self.width == 1:
                self._sum += int(counts[lo:n_ok].sum())
            else:
                self._sum = self._sum + counts[lo:n_ok].sum(axis=0)
            self._n += n_ok - lo
        if n_ok:
            self._last = counts[n_ok - 1].copy() if self.width > 1 else int(counts[n_ok - 1])
        self.tick += n_ok
        self._pos += n_ok
        if n_ok < len(words):
            self.fail(FailReason.LASER_FAULT)
        elif self._pos == len(seg.codes):
            self._decide()
        return n_ok

    # -- ending -------------------------------------------------------------------------------------
    def fail(self, reason: FailReason) -> None:
        """End the move now as FAILED (drive 0 V from here on)."""
        if not self.finished:
            self._set(MoveState.FAILED)
            self.reason = FailReason(reason)
            self.finished = True

    def abort(self) -> None:
        self.fail(FailReason.ABORTED)

    # -- segments and states ----------------------------------------------------------------------------
    def _set(self, state: MoveState) -> None:
        if state != self.state:
            self.state, self.state_tick = state, self.tick
            self.transitions.append((state.name.lower(), self.tick))

    def _begin(self, kind: str, codes: np.ndarray, measure_from: int) -> None:
        self._seg = _Segment(kind, np.ascontiguousarray(codes, dtype=np.uint8), int(measure_from))
        self._pos = 0
        self._sum = 0
        self._n = 0

    def _rest(self, ticks: int) -> np.ndarray:
        return np.zeros(ticks if self.width == 1 else (ticks, self.width), np.uint8)

    def _measure(self, settle: bool) -> None:
        c = self.cfg
        wait = c.settle_ticks if settle else 0
        self._begin("measure", self._rest(wait + c.average_ticks), wait)

    def _step_then_read(self, kind: str, codes: np.ndarray) -> None:
        """Run ``codes`` (a step or a train of them, ending at rest), then read for ``average_ticks``."""
        self._recent = []  # readings from before a step say nothing about after it
        self.steps += 1
        self._begin(kind, np.concatenate([codes, self._rest(self.cfg.average_ticks)]), len(codes))

    def _count_dead(self, moved: float, predicted: float) -> bool:
        """Judge a step against what the map (table) predicts, not the adapted gain, so a slider
        that does not move ends in NO_MOTION, not in a timeout: DEAD_STEPS in a row that moved less
        than NO_MOTION_FRACTION of ``predicted`` fail the move. True if it failed."""
        self._dead = self._dead + 1 if moved < NO_MOTION_FRACTION * predicted else 0
        if self._dead >= DEAD_STEPS:
            self.fail(FailReason.NO_MOTION)
            return True
        return False

    def _decide(self) -> None:
        raise NotImplementedError

    def _track_hold(self, e) -> None:
        """A reading after the first settle (its error ``e``): the largest error while holding."""

    def _arrive(self, e, inside) -> bool:
        """The window logic at a reading with error ``e``; ``inside(e)`` says whether an error is in
        the window. True: decided (finished, failed, or reading again); False: out of the window,
        state MOVING or HOLDING set, the caller chooses the next step."""
        c = self.cfg
        settled_once = self.settled_tick >= 0
        if settled_once:
            self._track_hold(e)
            if self.tick - self.settled_tick >= c.hold_ticks:
                self.finished = True
                return True
        elif self.tick >= c.timeout_ticks:
            self.fail(FailReason.TIMEOUT)
            return True
        is_in = inside(e)
        self._recent = (self._recent + [e])[-WINDOW_EXIT_READINGS:]
        if not is_in and self.window_tick >= 0:
            # once inside, it has left only when the mean of the last WINDOW_EXIT_READINGS readings
            # is outside too: sensor noise flips single readings near the edge, drift persists
            if len(self._recent) < WINDOW_EXIT_READINGS or inside(sum(self._recent) / len(self._recent)):
                self._measure(settle=False)
                return True
        if is_in:
            if self.window_tick < 0:
                self.window_tick = self.tick - self._n  # the reading that found it inside began here
            if self.tick - self.window_tick >= c.dwell_ticks:
                self._set(MoveState.SETTLED)
                if not settled_once:
                    self.settled_tick = self.tick
                    if c.hold_ticks == 0:
                        self.finished = True
                        return True
            else:
                self._set(MoveState.HOLDING if settled_once else MoveState.IN_WINDOW)
            self._measure(settle=False)
            return True
        self.window_tick = -1
        self._set(MoveState.HOLDING if settled_once else MoveState.MOVING)
        return False


class MoveController(SegmentedMove):
    """Closed-loop move toward ``cfg.target_counts`` with single steps from ``tables``."""

    def __init__(self, cfg: MoveConfig, tables: StepTables):
        super().__init__(cfg)
        self.tables = tables
        self.last_error = math.nan  # counts, target - position
        self.position = math.nan  # counts, last averaged reading
        self.max_hold_error = 0.0  # counts, over the readings after the first settle
        self.gain = {+1: 1.0, -1: 1.0}
        # per direction: shaped steps in use (for the rest of the move), the plain steps' measured efficiency
        self.shaped = {+1: False, -1: False}
        self.efficiency = {+1: 1.0, -1: 1.0}
        self._step: tuple | None = None  # (position before, predicted, gain used, code, shaped)
        self._coarse: dict | None = None
        self._coarse_off: set[int] = set()  # directions where coarse cycles proved slower than single steps
        self._measure(settle=False)

    def _decide(self) -> None:
        kind = self._seg.kind
        if kind == "coarse":
            self._coarse_cycle_done()
            return
        x = self._sum / self._n
        if kind == "step":
            self._judge_step(x)
            if self.finished:
                return
        self._evaluate(x)

    def _track_hold(self, e) -> None:
        self.max_hold_error = max(self.max_hold_error, abs(e))

    def _evaluate(self, x: float) -> None:
        c = self.cfg
        e = c.target_counts - x
        self.position, self.last_error = x, e
        if self._arrive(e, lambda err: abs(err) <= c.tol_counts):
            return
        direction = 1 if e > 0 else -1
        full_step = self.tables.largest(direction, c.max_code, self.shaped[direction]) * self.gain[direction]
        if direction not in self._coarse_off and abs(e) > COARSE_ENTRY_STEPS * full_step:
            self._start_coarse(direction, x)
        else:
            self._single_step(direction, abs(e), x)

    def _single_step(self, direction: int, distance: float, x: float) -> None:
        c = self.cfg
        g, shaped = self.gain[direction], self.shaped[direction]
        code, predicted = self.tables.choose(direction, distance, c.max_code, g, shaped)
        if code == 0:  # the map knows no amplitude that moves the slider this way
            self.fail(FailReason.NO_MOTION)
            return
        codes = single_step(code, c.period_ticks, direction, c.settle_ticks, c.shaper_half_ticks if shaped else 0)
        self._step = (x, predicted, g, code, shaped)
        self._step_then_read("step", codes)

    def _judge_step(self, x: float) -> None:
        """After a single step: adapt the gain of its direction (a step that fell short or went the
        wrong way halves it, so the next step is larger); steps that moved the slider by almost
        nothing of what the map predicts, DEAD_STEPS in a row, fail the move (no motion)."""
        before, predicted, g, _code, shaped = self._step
        self._step = None
        raw = abs(predicted) / g  # what the map itself predicts for this code
        if raw < MIN_ADAPT_COUNTS:
            return
        d = 1 if predicted > 0 else -1
        moved = (x - before) * d
        if not shaped and self.tables.has_shaped and self.cfg.shaper_half_ticks and raw >= MIN_PREDICTED_COUNTS:
            # how well the plain steps do what the map says: a step short by half or twice as long
            # both count 0.5 (a force against the motion shortens them, one with it makes them slide on)
            r = moved / raw
            self.efficiency[d] = 0.5 * self.efficiency[d] + 0.5 * (r if r <= 1.0 else 1.0 / r)
            if self.efficiency[d] * self._single_step_speed(d, False, 1.0) < SHAPED_SWITCH * self._single_step_speed(d, True, 1.0):
                # a force opposes this direction (a cable, a tilt): shaped steps for the rest of the move
                self.shaped[d], self.gain[d], self._dead = True, 1.0, 0
                return
        # a slider whose steps keep shrinking (blocked, a cable at the end of its reach) is dead
        if raw >= MIN_PREDICTED_COUNTS and self._count_dead(moved, raw):
            return
        self.gain[d] = adapted_gain(g, moved / abs(predicted), 1.0 if shaped else 0.5)

    def _start_coarse(self, direction: int, x: float) -> None:
        self._coarse = {"dir": direction, "start": x, "ref": x, "cycles": 0}
        self._recent = []
        self._coarse_cycle()

    def _coarse_cycle(self) -> None:
        c = self.cfg
        codes = coarse_cycle(c.max_code, c.period_ticks, self._coarse["dir"])
        self.steps += 1
        self._begin("coarse", codes, len(codes) - 1)

    def _coarse_cycle_done(self) -> None:
        c, k = self.cfg, self._coarse
        d, x = k["dir"], float(self._last)
        k["cycles"] += 1
        self.position, self.last_error = x, c.target_counts - x
        if self.settled_tick < 0 and self.tick >= c.timeout_ticks:
            self.fail(FailReason.TIMEOUT)
            return
        remaining = (c.target_counts - x) * d
        if k["cycles"] % COARSE_CHECK_CYCLES == 0:
            # cycles slower than single steps (a force against the motion makes the ringing of one
            # cycle spoil the next): single steps for the rest of this move, in this direction
            per_tick = (x - k["ref"]) * d / (COARSE_CHECK_CYCLES * c.period_ticks)
            if per_tick < self._single_step_speed(d):
                self._coarse_off.add(d)
                self._coarse = None
                self._measure(settle=True)
                return
            k["ref"] = x
        rate = (x - k["start"]) * d / k["cycles"]
        if remaining <= COARSE_STOP_CYCLES * max(rate, 0.0):
            self._coarse = None
            self._measure(settle=True)
        else:
            self._coarse_cycle()

    def _single_step_speed(self, d: int, shaped: bool | None = None, gain: float | None = None) -> float:
        """Counts per tick of full-amplitude single steps in direction ``d`` (map x gain), of the
        kind in use (``shaped``: of that kind; ``gain``: with that gain)."""
        c = self.cfg
        shaped = self.shaped[d] if shaped is None else shaped
        gain = self.gain[d] if gain is None else gain
        ticks = len(single_step(c.max_code, c.period_ticks, d, c.settle_ticks, c.shaper_half_ticks if shaped else 0))
        return self.tables.largest(d, c.max_code, shaped) * gain / (ticks + c.average_ticks)

    # -- what the device reports -------------------------------------------------------------------
    def status(self) -> dict:
        """State, the tick it began, steps, last error (counts) and the rest of MoveStatus."""
        return {"state": self.state, "state_tick": self.state_tick, "reason": self.reason, "tick": self.tick,
                "steps": self.steps, "last_error_counts": self.last_error, "settled_tick": self.settled_tick,
                "window_tick": self.window_tick, "max_hold_error_counts": self.max_hold_error, "finished": self.finished}
