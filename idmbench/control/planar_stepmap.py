"""The planar step table: what one coarse cycle, and one single step at each of a few amplitudes,
of each of the eight step kinds does to the plate pose (x, y, theta).

File format (CSV with a ``#`` metadata header, like recordings and the 1-D step map)::

    # idmbench planar step table
    # freq_hz: 500
    # settle_ticks: 40
    # average_ticks: 32
    # coarse_cycles: 10
    # optics_n: 128
    # source: idmbench calibrate steps --stage planar --model (...)
    kind,mode,amp_v,dx_m,dy_m,dtheta_rad
    pair30,cycle,100,1.685e-06,9.478e-07,1.2e-08
    ...
    pair30,single,100,2.133e-06,9.966e-07,-4.06e-08
    pair30,single,78.43,...

``kind`` is one of :data:`~idmbench.control.planar.STEP_KINDS`; ``mode`` ``cycle`` is one coarse
cycle (the mean of a train of ``coarse_cycles`` at ``amp_v``, :mod:`idmbench.control.planar_steps`),
``single`` one single step from rest at ``amp_v`` (V at the piezo); dx, dy in m, dtheta in rad
(counter-clockwise positive), the plate's pose from the three laser axes. Every kind has one
``cycle`` row and ``single`` rows at the same amplitudes.

:class:`PlanarStepTables` is what the controller uses: the single steps interpolated linearly onto
every DA code (linear from 0 V below the first amplitude, the last value above the largest).
"""

from __future__ import annotations

import io
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from idmbench.control.mapfile import StepMapError, header_text, pop_shape, read_text, split_rows, write_atomic
from idmbench.control.planar import STEP_KINDS, PlanarStepTable
from idmbench.control.steps import code_volts

HEADER = "idmbench planar step table"
COLUMNS = ("kind", "mode", "amp_v", "dx_m", "dy_m", "dtheta_rad")
MAX_AMPLITUDES = 32
MIN_USEFUL_STEP_M = 10e-9  # no kind moving the plate this far: blocked
MAX_STEP_M = 1e-4
MAX_STEP_RAD = 0.01


@dataclass(frozen=True)
class PlanarStepMap:
    """Per-kind pose changes (SI), and how they were measured.

    Attributes
    ----------
    coarse_amp_v : amplitude of the coarse cycles, V
    coarse : (8, 3) one coarse cycle of each kind: dx_m, dy_m, dtheta_rad
    amp_v : (n,) single-step amplitudes, V, strictly increasing
    single : (8, n, 3) one single step of each kind at each amplitude
    freq_hz, settle_ticks, average_ticks : the step shapes (as for the 1-D step map)
    coarse_cycles : cycles per train in the calibration (the cycle rows are the train's mean)
    """

    coarse_amp_v: float
    coarse: np.ndarray
    amp_v: tuple[float, ...]
    single: np.ndarray
    freq_hz: float = 500.0
    settle_ticks: int = 40
    average_ticks: int = 32
    coarse_cycles: int = 10
    meta: dict = field(default_factory=dict, compare=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "amp_v", tuple(float(a) for a in self.amp_v))
        object.__setattr__(self, "coarse", np.asarray(self.coarse, dtype=np.float64).reshape(len(STEP_KINDS), 3))
        object.__setattr__(self, "single", np.asarray(self.single, dtype=np.float64).reshape(len(STEP_KINDS), -1, 3))
        self.validate()

    def __eq__(self, other) -> bool:
        return (isinstance(other, PlanarStepMap) and self.amp_v == other.amp_v
                and np.array_equal(self.coarse, other.coarse) and np.array_equal(self.single, other.single)
                and (self.coarse_amp_v, self.freq_hz, self.settle_ticks, self.average_ticks, self.coarse_cycles)
                == (other.coarse_amp_v, other.freq_hz, other.settle_ticks, other.average_ticks, other.coarse_cycles))

    def validate(self) -> "PlanarStepMap":
        a = np.asarray(self.amp_v)
        if not 1 <= len(a) <= MAX_AMPLITUDES:
            raise StepMapError(f"planar step table: needs 1..{MAX_AMPLITUDES} amplitudes, got {len(a)}")
        if self.single.shape != (len(STEP_KINDS), len(a), 3):
            raise StepMapError("planar step table: every kind needs a single step at every amplitude")
        if not (np.all(np.isfinite(self.coarse)) and np.all(np.isfinite(self.single)) and np.all(np.isfinite(a))):
            raise StepMapError("planar step table: non-finite value")
        if a[0] <= 0 or a[-1] > 100.0 or np.any(np.diff(a) <= 0) or not 0 < self.coarse_amp_v <= 100.0:
            raise StepMapError("planar step table: amplitudes must increase strictly within (0, 100] V")
        for arr in (self.coarse, self.single.reshape(-1, 3)):
            if np.max(np.abs(arr[:, :2])) > MAX_STEP_M or np.max(np.abs(arr[:, 2])) > MAX_STEP_RAD:
                raise StepMapError("planar step table: a step of more than 100 um or 10 mrad is not one step")
        if not (0 < self.freq_hz <= 5000.0):
            raise StepMapError(f"planar step table: freq_hz {self.freq_hz!r} outside (0, 5000]")
        if not (1 <= int(self.settle_ticks) <= 10000 and 1 <= int(self.average_ticks) <= 10000
                and 1 <= int(self.coarse_cycles) <= 10000):
            raise StepMapError("planar step table: settle_ticks, average_ticks, coarse_cycles must be in 1..10000")
        largest = np.max(np.hypot(self.single[:6, :, 0], self.single[:6, :, 1]))
        if largest < MIN_USEFUL_STEP_M:
            raise StepMapError(f"planar step table: no pair step moves the plate {MIN_USEFUL_STEP_M * 1e9:.0f} nm "
                               f"(largest {largest * 1e9:.3g} nm): is it blocked?")
        return self

    def coarse_table(self) -> PlanarStepTable:
        return PlanarStepTable(STEP_KINDS, self.coarse)

    def tables(self) -> "PlanarStepTables":
        return PlanarStepTables.from_map(self)

    # -- file ---------------------------------------------------------------------------------
    def to_csv(self) -> str:
        first = {"freq_hz": f"{self.freq_hz:g}", "settle_ticks": self.settle_ticks, "average_ticks": self.average_ticks,
                 "coarse_cycles": self.coarse_cycles}
        buf = io.StringIO(header_text(HEADER, first, self.meta, COLUMNS))
        buf.seek(0, io.SEEK_END)
        for i, kind in enumerate(STEP_KINDS):
            buf.write(f"{kind},cycle,{self.coarse_amp_v:.9g},{self.coarse[i, 0]:.6e},{self.coarse[i, 1]:.6e},"
                      f"{self.coarse[i, 2]:.6e}\n")
        for i, kind in enumerate(STEP_KINDS):
            for j in reversed(range(len(self.amp_v))):
                s = self.single[i, j]
                buf.write(f"{kind},single,{self.amp_v[j]:.9g},{s[0]:.6e},{s[1]:.6e},{s[2]:.6e}\n")
        return buf.getvalue()

    def write(self, path: str | Path) -> Path:
        return write_atomic(path, self.to_csv(), "planar step table")

    @classmethod
    def parse(cls, text: str, source: str = "<string>") -> "PlanarStepMap":
        meta, header, lines = split_rows(text, COLUMNS, source)
        cycle: dict[str, tuple[float, np.ndarray]] = {}
        single: dict[tuple[str, float], np.ndarray] = {}
        for lineno, parts in lines:
            try:
                kind, mode = parts[header.index("kind")], parts[header.index("mode")].lower()
                amp, dx, dy, dth = (float(parts[header.index(c)]) for c in COLUMNS[2:])
            except (ValueError, IndexError):
                raise StepMapError(f"{source}: line {lineno} is not kind,mode and four numbers") from None
            if kind not in STEP_KINDS or mode not in ("cycle", "single"):
                raise StepMapError(f"{source}: line {lineno}: unknown kind {kind!r} or mode {mode!r} "
                                   f"(kinds {', '.join(STEP_KINDS)}; modes cycle, single)")
            vec = np.array([dx, dy, dth])
            if mode == "cycle":
                cycle[kind] = (amp, vec)
            else:
                single[(kind, amp)] = vec
        if not cycle:
            raise StepMapError(f"{source}: no step rows ({','.join(COLUMNS)})")
        missing = [k for k in STEP_KINDS if k not in cycle]
        amps = sorted({a for _, a in single})
        if missing or any((k, a) not in single for k in STEP_KINDS for a in amps) or not amps:
            raise StepMapError(f"{source}: every kind needs one cycle row and single rows at the same amplitudes"
                               + (f" (missing {', '.join(missing)})" if missing else ""))
        if len({a for a, _ in cycle.values()}) != 1:
            raise StepMapError(f"{source}: the cycle rows differ in amplitude")
        freq, settle, average, ncyc = pop_shape(meta, source, coarse_cycles=10)
        coarse = np.array([cycle[k][1] for k in STEP_KINDS])
        sing = np.array([[single[(k, a)] for a in amps] for k in STEP_KINDS])
        try:
            return cls(cycle[STEP_KINDS[0]][0], coarse, tuple(amps), sing, freq, settle, average, ncyc, meta)
        except StepMapError as exc:
            raise StepMapError(f"{source}: {exc}") from None

    @classmethod
    def read(cls, path: str | Path) -> "PlanarStepMap":
        return cls.parse(*read_text(path, "planar step table"))


@dataclass(frozen=True)
class PlanarStepTables:
    """The table on every DA code: ``single[k, c]`` = (dx_m, dy_m, dtheta_rad) of kind k at code c
    (256 codes), ``coarse[k]`` one coarse cycle, ``coarse_code`` the DA code of the coarse cycles."""

    single: np.ndarray  # (8, 256, 3)
    coarse: np.ndarray  # (8, 3)
    coarse_code: int

    @classmethod
    def from_map(cls, m: PlanarStepMap) -> "PlanarStepTables":
        code_v = np.array([code_volts(c) for c in range(256)])
        a = np.asarray(m.amp_v)
        out = np.zeros((len(STEP_KINDS), 256, 3))
        for k in range(len(STEP_KINDS)):
            for j in range(3):
                col = np.interp(code_v, a, m.single[k, :, j])
                low = code_v < a[0]
                col[low] = code_v[low] / a[0] * m.single[k, 0, j]
                out[k, :, j] = col
        return cls(out, m.coarse.copy(), int(round(m.coarse_amp_v / 100.0 * 255)))
