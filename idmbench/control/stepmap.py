"""The step-size map: single-step size against amplitude, forward and backward.

File format (CSV with a ``#`` metadata header, like recordings)::

    # idmbench step-size map
    # freq_hz: 500
    # settle_ticks: 40
    # average_ticks: 32
    # optics_n: 128
    # source: idmbench calibrate steps --model
    # shaper_half_ticks: 4        (optional, with the two shaped_ columns)
    amp_v,forward_m,backward_m[,shaped_forward_m,shaped_backward_m]
    0.3922,0,0
    ...

``amp_v`` is the step amplitude at the piezo (V, increasing), ``forward_m`` / ``backward_m`` the
signed displacement of one single step from rest (m; forward positive, backward negative where
the step works). The map is only valid for the step shapes it was measured with (``freq_hz``,
``settle_ticks``; :mod:`idmbench.control.steps`). The optional columns ``shaped_forward_m``,
``shaped_backward_m`` are the same for the shaped steps with the ZVD spacing ``shaper_half_ticks``
(metadata, ticks): maps without them (older files) have plain steps only; readers that do not
know them ignore the extra columns and keep the key as metadata.

:class:`StepTables` is what the controller uses: the map interpolated linearly onto every DA code
(0 below the first amplitude, the last value above it), in laser counts.
"""

from __future__ import annotations

import io
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from idmbench.control.mapfile import StepMapError, header_text, pop_shape, read_text, split_rows, write_atomic
from idmbench.control.steps import MAX_SHAPER_HALF_TICKS
from idmbench.model.constants import count_m

HEADER = "idmbench step-size map"
COLUMNS = ("amp_v", "forward_m", "backward_m")
SHAPED_COLUMNS = ("shaped_forward_m", "shaped_backward_m")
MAX_POINTS = 256
MIN_USEFUL_STEP_M = 10e-9  # a map whose largest steps are smaller than this cannot position anything


@dataclass(frozen=True)
class StepMap:
    """Single-step displacement (m) against amplitude (V), both directions, and how it was measured.

    Attributes
    ----------
    amp_v : amplitudes, V, strictly increasing, 0 < a <= 100
    forward_m, backward_m : signed displacement of one forward / backward single step, m
    freq_hz : step frequency (the period of one step), Hz
    settle_ticks : ticks waited at rest after a step (and at the peak of a backward step)
    average_ticks : ticks averaged to read a position
    meta : other metadata (source, optics_n, ringing_hz, ...)
    shaper_half_ticks : ZVD spacing of the shaped steps, ticks (0: the map has no shaped steps)
    shaped_forward_m, shaped_backward_m : the same as forward_m / backward_m for shaped steps, m;
        empty when ``shaper_half_ticks`` is 0
    """

    amp_v: tuple[float, ...]
    forward_m: tuple[float, ...]
    backward_m: tuple[float, ...]
    freq_hz: float = 500.0
    settle_ticks: int = 40
    average_ticks: int = 32
    meta: dict = field(default_factory=dict, compare=False)
    shaper_half_ticks: int = 0
    shaped_forward_m: tuple[float, ...] = ()
    shaped_backward_m: tuple[float, ...] = ()

    def __post_init__(self) -> None:
        for name in ("amp_v", "forward_m", "backward_m", *SHAPED_COLUMNS):
            object.__setattr__(self, name, tuple(float(v) for v in getattr(self, name)))
        self.validate()

    def validate(self) -> "StepMap":
        a = np.asarray(self.amp_v)
        if not 1 <= len(a) <= MAX_POINTS:
            raise StepMapError(f"step map: needs 1..{MAX_POINTS} amplitudes, got {len(a)}")
        if len(self.forward_m) != len(a) or len(self.backward_m) != len(a):
            raise StepMapError("step map: amp_v, forward_m and backward_m differ in length")
        vals = np.concatenate([a, self.forward_m, self.backward_m])
        if not np.all(np.isfinite(vals)):
            raise StepMapError("step map: non-finite value")
        if a[0] <= 0 or a[-1] > 100.0 or np.any(np.diff(a) <= 0):
            raise StepMapError("step map: amp_v must increase strictly within (0, 100] V")
        if np.max(np.abs(vals[len(a):])) > 1e-4:
            raise StepMapError("step map: a step of more than 100 um is not a single step")
        if not (math.isfinite(self.freq_hz) and 0 < self.freq_hz <= 5000.0):
            raise StepMapError(f"step map: freq_hz {self.freq_hz!r} outside (0, 5000]")
        if not (1 <= int(self.settle_ticks) <= 10000 and 1 <= int(self.average_ticks) <= 10000):
            raise StepMapError("step map: settle_ticks and average_ticks must be in 1..10000")
        if not 0 <= int(self.shaper_half_ticks) <= MAX_SHAPER_HALF_TICKS:
            raise StepMapError(f"step map: shaper_half_ticks {self.shaper_half_ticks!r} outside 0..{MAX_SHAPER_HALF_TICKS}")
        n_shaped = len(a) if self.shaper_half_ticks else 0
        if len(self.shaped_forward_m) != n_shaped or len(self.shaped_backward_m) != n_shaped:
            raise StepMapError("step map: shaped steps need shaper_half_ticks > 0 and one forward and one backward "
                               "value per amplitude" if n_shaped else "step map: shaped steps without shaper_half_ticks")
        shaped = np.concatenate([self.shaped_forward_m, self.shaped_backward_m])
        if not np.all(np.isfinite(shaped)) or (shaped.size and np.max(np.abs(shaped)) > 1e-4):
            raise StepMapError("step map: a shaped step is not finite or larger than 100 um")
        if max(self.forward_m) < MIN_USEFUL_STEP_M or min(self.backward_m) > -MIN_USEFUL_STEP_M:
            raise StepMapError(f"step map: no amplitude moves the slider {MIN_USEFUL_STEP_M * 1e9:.0f} nm both ways "
                               f"(largest steps {max(self.forward_m) * 1e9:.3g} nm forward, "
                               f"{min(self.backward_m) * 1e9:.3g} nm backward): is it blocked?")
        return self

    # -- file ---------------------------------------------------------------------------------
    def to_csv(self) -> str:
        shaped = bool(self.shaper_half_ticks)
        first = {"freq_hz": f"{self.freq_hz:g}", "settle_ticks": self.settle_ticks, "average_ticks": self.average_ticks,
                 **({"shaper_half_ticks": int(self.shaper_half_ticks)} if shaped else {})}
        meta = {k: v for k, v in self.meta.items() if k != "shaper_half_ticks"}
        buf = io.StringIO(header_text(HEADER, first, meta, COLUMNS + (SHAPED_COLUMNS if shaped else ())))
        buf.seek(0, io.SEEK_END)
        for i, (a, f, b) in enumerate(zip(self.amp_v, self.forward_m, self.backward_m)):
            more = f",{self.shaped_forward_m[i]:.6e},{self.shaped_backward_m[i]:.6e}" if shaped else ""
            buf.write(f"{a:.6g},{f:.6e},{b:.6e}{more}\n")
        return buf.getvalue()

    def write(self, path: str | Path) -> Path:
        return write_atomic(path, self.to_csv(), "step map")

    @classmethod
    def parse(cls, text: str, source: str = "<string>") -> "StepMap":
        meta, header, lines = split_rows(text, COLUMNS, source)
        cols = COLUMNS + (SHAPED_COLUMNS if all(c in header for c in SHAPED_COLUMNS) else ())
        rows = []
        for lineno, parts in lines:
            try:
                rows.append([float(parts[header.index(c)]) for c in cols])
            except (ValueError, IndexError):
                raise StepMapError(f"{source}: line {lineno} is not {len(cols)} numbers") from None
        if not rows:
            raise StepMapError(f"{source}: no step-size rows (amp_v,forward_m,backward_m)")
        freq, settle, average, shaper = pop_shape(meta, source, shaper_half_ticks=0)
        arr = np.asarray(rows)
        try:
            shaped = (tuple(arr[:, 3]), tuple(arr[:, 4])) if arr.shape[1] == 5 else ((), ())
            return cls(tuple(arr[:, 0]), tuple(arr[:, 1]), tuple(arr[:, 2]), freq, settle, average, meta, shaper, *shaped)
        except StepMapError as exc:
            raise StepMapError(f"{source}: {exc}") from None

    @classmethod
    def read(cls, path: str | Path) -> "StepMap":
        return cls.parse(*read_text(path, "step map"))

    def tables(self, optics_n: int) -> "StepTables":
        return StepTables.from_map(self, optics_n)


def _on_every_code(amp_v, steps_m, optics_n: int) -> np.ndarray:
    """Steps (m) at amplitudes ``amp_v`` (V) -> counts on every DA code (linear; from 0 V below the first)."""
    code_v = np.arange(256) * 100.0 / 255.0
    a, cm = np.asarray(amp_v), count_m(optics_n)
    out = np.interp(code_v, a, np.asarray(steps_m) / cm, left=0.0)
    out[code_v < a[0]] = code_v[code_v < a[0]] / a[0] * steps_m[0] / cm
    return out


@dataclass(frozen=True)
class StepTables:
    """The map on every DA code, in laser counts: ``forward[c]``, ``backward[c]`` (signed), and the
    shaped steps' ``shaped_forward``, ``shaped_backward`` (None when the map has none)."""

    forward: np.ndarray
    backward: np.ndarray
    shaped_forward: np.ndarray | None = None
    shaped_backward: np.ndarray | None = None

    @classmethod
    def from_map(cls, m: StepMap, optics_n: int) -> "StepTables":
        shaped = ((_on_every_code(m.amp_v, m.shaped_forward_m, optics_n),
                   _on_every_code(m.amp_v, m.shaped_backward_m, optics_n)) if m.shaper_half_ticks else (None, None))
        return cls(_on_every_code(m.amp_v, m.forward_m, optics_n), _on_every_code(m.amp_v, m.backward_m, optics_n),
                   *shaped)

    @property
    def has_shaped(self) -> bool:
        return self.shaped_forward is not None

    def signed(self, direction: int, shaped: bool = False) -> np.ndarray:
        if shaped:
            return self.shaped_forward if direction > 0 else self.shaped_backward
        return self.forward if direction > 0 else self.backward

    def largest(self, direction: int, max_code: int, shaped: bool = False) -> float:
        """The largest step (counts, > 0) in ``direction`` with codes up to ``max_code``; 0 if none."""
        s = self.signed(direction, shaped)[: max_code + 1] * direction
        return float(max(0.0, s.max()))

    def choose(self, direction: int, distance: float, max_code: int, gain: float = 1.0,
               shaped: bool = False) -> tuple[int, float]:
        """DA code whose predicted step (x ``gain``) best covers ``distance`` counts (> 0) in ``direction``
        (of the shaped steps if ``shaped``).

        Beyond the largest step the distance is split into equal steps (the remaining error divided
        by the predicted step). Returns ``(code, predicted signed step in counts)``; code 0 when no
        amplitude moves that way.
        """
        s = self.signed(direction, shaped)[: max_code + 1] * direction * gain
        usable = np.flatnonzero(s > 0)
        if usable.size == 0:
            return 0, 0.0
        n = max(1, math.ceil(distance / float(s[usable].max())))
        want = distance / n
        c = int(usable[np.argmin(np.abs(s[usable] - want))])
        return c, float(s[c]) * direction
