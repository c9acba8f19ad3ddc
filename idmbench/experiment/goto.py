"""``idmbench goto`` and ``idmbench calibrate steps``: closed-loop moves on the bench or its model.

Nothing moves before a :class:`GotoRequest` exists (targets inside the profile's travel, a window
of at least one laser count, sane times). On the bench the step map is sent to the device, then
each target is one device run (ConfigureMove, Start, the samples streamed into a recording like
every run, MoveStatus). The host model runs the same controller on the host's BenchModel and
gives the emulator's recording bit for bit (tests/test_closed_loop.py).

Figures of a move come from its recording (the laser words), not from the controller's word:
readings are sliding means over the controller's ``average_ticks`` (over HOLD_AVERAGE_TICKS for
the error while holding), so 2 nm of sensor noise does not count as error. What the planar goto
shares with this one (checks, recorded runs, the model run) is :mod:`idmbench.experiment.closed_loop`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Callable

import numpy as np

from idmbench.control.stepmap import StepMap, StepMapError
from idmbench.errors import ConfigError
from idmbench.experiment.closed_loop import (
    DEFAULT_DWELL_S, DEFAULT_FREQ_HZ, DEFAULT_TIMEOUT_S, HOLD_AVERAGE_TICKS, MoveFailed, check_table_capacity,
    check_times_and_limits, check_tol_m, fmt_m, read_step_map_file, run_move_on_model, sliding_mean, status_dict,
    stream_move_run, stream_table_run,
)
from idmbench.model.constants import FS_HZ, V_MAX, count_m
from idmbench.model.drive import WaveSpec, codes_to_volts
from idmbench.model.profile import DeviceProfile, ProfileError, load_profile
from idmbench.model.sensor import counts_to_m, decode_words
from idmbench.protocol import ConfigureMove, MoveFail, MoveState
from idmbench.recording import RecordingWriter

DEFAULT_TOL_M = 5e-9


# ------------------------------------------------------------------------------------ the request



@dataclass(frozen=True)
class GotoRequest:
    """Closed-loop moves, fully validated (SI units)."""

    targets_m: tuple[float, ...]
    tol_m: float = DEFAULT_TOL_M
    dwell_s: float = DEFAULT_DWELL_S
    timeout_s: float = DEFAULT_TIMEOUT_S
    hold_s: float = 0.0
    max_amp_v: float = V_MAX
    freq_hz: float = DEFAULT_FREQ_HZ
    step_map: StepMap | None = None  # None: measure it on the bench (or model) first
    step_map_file: str | None = None
    device_file: str | None = None
    profile: DeviceProfile = field(default_factory=DeviceProfile)
    out: Path | None = None

    @classmethod
    def from_options(cls, *, targets_m, tol_m=DEFAULT_TOL_M, dwell_s=DEFAULT_DWELL_S, timeout_s=DEFAULT_TIMEOUT_S,
                     hold_s=0.0, max_amp_v=V_MAX, freq_hz=None, step_map_file=None, device_file=None,
                     out=None, profile: DeviceProfile | None = None) -> "GotoRequest":
        """Validate everything before the bench is touched; ConfigError (one line) otherwise.

        ``profile``: the bench's profile when it is not read from ``device_file`` (benchmarks)."""
        try:
            profile = profile or load_profile(device_file)
        except ProfileError as exc:
            raise ConfigError(str(exc)) from None
        if profile.is_planar:
            raise ConfigError("a planar device profile: use goto --stage planar X Y THETA; nothing moved")
        step_map, freq_hz = read_step_map_file(StepMap, step_map_file, freq_hz)
        req = cls(tuple(float(t) for t in targets_m), float(tol_m), float(dwell_s), float(timeout_s), float(hold_s),
                  float(max_amp_v), freq_hz, step_map, step_map_file, device_file, profile, Path(out) if out else None)
        req.check(profile.sensor.optics_n, profile.device.travel_m, profile.device.max_amp_v)
        if req.out is not None:
            from idmbench.experiment.bench import check_writable

            check_writable(req.out)
        return req

    def check(self, optics_n: int, travel_m: float | None, max_amp_v: float) -> None:
        """Refuse (ConfigError) what the bench could not do; called again with the device's HELLO."""
        if not self.targets_m:
            raise ConfigError("no target given")
        for t in self.targets_m:
            if not math.isfinite(t):
                raise ConfigError(f"target {t!r} is not a finite number")
            if travel_m is not None and abs(t) > travel_m:
                raise ConfigError(f"target {fmt_m(t)} beyond the travel +-{fmt_m(travel_m)} of the device profile; "
                                  f"nothing moved")
        check_tol_m(self.tol_m, optics_n)
        check_times_and_limits(self, max_amp_v)

    def request(self, target_m: float, optics_n: int, fs_hz: float = FS_HZ) -> ConfigureMove:
        """The ConfigureMove message of one target."""
        one = count_m(optics_n)
        ticks = lambda s: int(round(s * fs_hz))  # noqa: E731
        return ConfigureMove(target_counts=target_m / one, tol_counts=self.tol_m / one, dwell_ticks=ticks(self.dwell_s),
                             timeout_ticks=max(1, ticks(self.timeout_s)), hold_ticks=ticks(self.hold_s),
                             max_amp_v=self.max_amp_v, freq_hz=self.freq_hz)

    def meta(self, target_m: float, index: int) -> dict:
        return {"mode": "goto", "setup": "idm", "fs_hz": int(FS_HZ), "target_m": repr(target_m), "move": index,
                "tol_m": repr(self.tol_m), "dwell_s": self.dwell_s, "timeout_s": self.timeout_s, "hold_s": self.hold_s,
                "max_amp_v": self.max_amp_v, "freq_hz": self.freq_hz, "step_map": self.step_map_file or "measured now"}

    def out_path(self, index: int) -> Path | None:
        if self.out is None:
            return None
        if len(self.targets_m) == 1:
            return self.out
        return self.out.with_name(f"{self.out.stem}-{index + 1:03d}{self.out.suffix or '.csv'}")


def read_targets(path: str) -> list[float]:
    """Targets from a text file: one length with its unit per line (``12.5um``); ``#`` comments."""
    from idmbench.units import parse_length

    try:
        lines = Path(path).read_text(encoding="utf-8").splitlines()
    except OSError as exc:
        raise ConfigError(f"cannot read targets {path}: {exc.strerror or exc}") from None
    out = []
    for i, line in enumerate(lines, 1):
        s = line.split("#", 1)[0].strip()
        for tok in s.replace(",", " ").split():
            out.append(parse_length(tok, f"{path} line {i}: target"))
    if not out:
        raise ConfigError(f"{path}: no targets")
    return out


# ------------------------------------------------------------------------------------ results


@dataclass
class MoveResult:
    """One move, as its recording shows it (SI units)."""

    target_m: float
    status: str  # settled | holding | in_window | moving | failed
    reason: str  # "" or timeout | no_motion | laser_fault | aborted
    final_error_m: float | None
    settle_time_s: float | None
    steps: int
    overshoot_m: float | None
    max_error_while_holding_m: float | None
    samples: int
    out: Path | None = None
    transitions: list | None = None
    complete: bool = True

    def as_json(self) -> dict:
        d = {k: getattr(self, k) for k in ("target_m", "status", "reason", "final_error_m", "settle_time_s", "steps",
                                            "overshoot_m", "max_error_while_holding_m", "samples", "complete")}
        d["out"] = str(self.out) if self.out else None
        if self.transitions is not None:
            d["transitions"] = [{"state": s, "t_s": t / FS_HZ} for s, t in self.transitions]
        return d


def move_result(counts: np.ndarray, target_m: float, optics_n: int, average_ticks: int, status: dict,
                fs_hz: float = FS_HZ) -> MoveResult:
    """Figures of one move from its recorded counts and the device's MoveStatus (as a dict)."""
    one = count_m(optics_n)
    target = target_m / one
    state = MoveState(status["state"])
    reason = MoveFail(status["reason"])
    settled = status["settled_tick"] if status["settled"] else None
    sm = sliding_mean(counts, average_ticks)
    final = float(sm[-1] - target) * one if len(sm) else None
    overshoot = None
    if len(sm):
        direction = 1.0 if target >= sm[0] else -1.0
        overshoot = max(0.0, float(np.max((sm - target) * direction))) * one
    hold_err = None
    hold = sliding_mean(counts[settled:], HOLD_AVERAGE_TICKS) if settled is not None else np.zeros(0)
    if len(hold):
        hold_err = float(np.max(np.abs(hold - target))) * one  # means of the samples after settling
    return MoveResult(target_m, state.name.lower(), "" if reason == MoveFail.NONE else reason.name.lower(), final,
                      None if settled is None else settled / fs_hz, int(status["steps"]), overshoot, hold_err,
                      len(counts))


# ------------------------------------------------------------------------------------ calibration


STEP_KINDS = ("both", "plain")


@dataclass(frozen=True)
class CalibrationPlan:
    """How the step map is measured.

    ``steps``: ``"both"`` (default: the plain steps and the shaped ones, whose ZVD spacing is
    ``shaper_half_ticks`` or, when None, measured first by the ringing probe; the controller uses
    the shaped steps in a direction where the plain ones fall short) or ``"plain"`` (plain only).
    ``ringing``: (Hz, damping ratio) the probe found (noted in the map's metadata).
    """

    freq_hz: float = DEFAULT_FREQ_HZ
    settle_ticks: int = 40
    average_ticks: int = 32
    steps: str = "both"
    shaper_half_ticks: int | None = None
    ringing: tuple[float, float] | None = None

    def __post_init__(self) -> None:
        if self.steps not in STEP_KINDS:
            raise ConfigError(f"steps {self.steps!r}: choose {' or '.join(STEP_KINDS)}")
        if self.shaper_half_ticks is not None:
            from idmbench.control.steps import MAX_SHAPER_HALF_TICKS

            if not 1 <= int(self.shaper_half_ticks) <= MAX_SHAPER_HALF_TICKS:
                raise ConfigError(f"shaper half-period {self.shaper_half_ticks} ticks outside 1..{MAX_SHAPER_HALF_TICKS}")

    @property
    def needs_probe(self) -> bool:
        return self.steps == "both" and self.shaper_half_ticks is None

    def probe(self):
        from idmbench.control.calibrate import ringing_probe_table

        return ringing_probe_table(self.freq_hz, self.settle_ticks)

    def shaper_from_probe(self, counts, edges, fs_hz: float) -> "CalibrationPlan":
        """This plan with the shaper spacing read off the probe's counts (and the ringing noted)."""
        from idmbench.control.calibrate import analyse_ringing, shaper_half_ticks

        try:
            f, zeta = analyse_ringing(counts, edges, fs_hz)
        except ValueError as exc:  # the slider did not move: the map run would be refused the same way
            raise StepMapError(f"step calibration: {exc}: is it blocked?") from None
        return replace(self, shaper_half_ticks=shaper_half_ticks(f, fs_hz), ringing=(f, zeta))

    def half_ticks(self) -> int:
        return 0 if self.steps == "plain" else int(self.shaper_half_ticks or 0)

    def table(self, shaped: bool = False):
        """The calibration run of the plain steps (of the shaped ones if ``shaped``): codes, readings."""
        from idmbench.control.calibrate import calibration_table

        return calibration_table(self.freq_hz, self.settle_ticks, self.average_ticks,
                                 shaper_half_ticks=self.half_ticks() if shaped else 0)

    def analyse(self, counts, readings, optics_n: int, source: str, shaped=None) -> StepMap:
        """The map from the plain run's counts and readings (and ``shaped``: the shaped run's)."""
        from idmbench.control.calibrate import analyse

        meta = {"source": source}
        if self.ringing:
            f, zeta = self.ringing
            meta.update(ringing_hz=f"{f:.1f}", ringing_damping=f"{zeta:.3f}")
        return analyse(counts, readings, self.freq_hz, optics_n, self.settle_ticks, self.average_ticks,
                       meta=meta, shaped=shaped if self.half_ticks() else None, shaper_half_ticks=self.half_ticks())


def calibrate_on_model(profile: DeviceProfile, plan: CalibrationPlan, bench=None) -> StepMap:
    """The step map measured on the host model (a fresh bench unless ``bench`` is given): the
    ringing probe when needed, the shaped steps, the plain steps (each run starts from rest; the
    plain run last, so the bench is left as a plain-only calibration leaves it)."""
    from idmbench.model.bench import BenchModel

    bench = bench or BenchModel(profile, "idm")

    def run(codes):
        bench.reset()  # as a device run starts from rest
        return bench.step(codes)

    if plan.needs_probe:
        probe, edges = plan.probe()
        plan = plan.shaper_from_probe(run(probe), edges, bench.plant.fs_hz)
    shaped = None
    if plan.half_ticks():
        s_table, s_readings = plan.table(shaped=True)
        shaped = (run(s_table), s_readings)
    table, readings = plan.table()
    counts = run(table)
    return plan.analyse(counts, readings, profile.sensor.optics_n, f"idmbench calibrate steps --model ({profile.source})",
                        shaped)


def _table_run(client, info, table: np.ndarray, meta: dict, out_csv: Path | None) -> np.ndarray:
    """One DA-table run on the bench (recorded to ``out_csv``); the counts."""
    from idmbench.experiment.runner import make_ready

    check_table_capacity(table, info)
    spec = WaveSpec(wave="table", cycles=1, table=table.tobytes())
    writer = RecordingWriter(out_csv, meta, ("da_code", "word"), fs_hz=info.fs_hz) if out_csv else None
    make_ready(client)
    client.configure(spec, "idm", info.fs_hz)
    return stream_table_run(client, len(table), writer)


def part_path(out_csv: Path, part: str) -> Path:
    """Where the ``part`` run (probe, shaped) of a calibration recorded to ``out_csv`` is recorded."""
    return out_csv.with_name(f"{out_csv.stem}-{part}{out_csv.suffix}")


def calibrate_on_bench(bench, plan: CalibrationPlan, out_csv: Path | None = None) -> StepMap:
    """The step map measured on the connected bench: the ringing probe when the plan needs it, the
    run of the shaped steps (recorded to ``part_path(out_csv, "probe")``, ``part_path(out_csv,
    "shaped")``), the run of the plain steps (recorded to ``out_csv``), as on the model."""
    client = bench.client
    info = client.info or client.hello()
    meta = {"mode": "calibrate_steps", "setup": "idm", "fs_hz": int(info.fs_hz), "optics_n": info.optics_n,
            "wave": "table", "freq_hz": plan.freq_hz, "settle_ticks": plan.settle_ticks}
    if plan.needs_probe:
        probe, edges = plan.probe()
        counts = _table_run(client, info, probe, {**meta, "mode": "ringing_probe"},
                            part_path(out_csv, "probe") if out_csv else None)
        plan = plan.shaper_from_probe(counts, edges, float(info.fs_hz))
    shaped = None
    if plan.half_ticks():
        s_table, s_readings = plan.table(shaped=True)
        shaped = (_table_run(client, info, s_table, {**meta, "shaper_half_ticks": plan.half_ticks()},
                             part_path(out_csv, "shaped") if out_csv else None), s_readings)
    table, readings = plan.table()
    counts = _table_run(client, info, table, meta, out_csv)
    return plan.analyse(counts, readings, int(info.optics_n), f"idmbench calibrate steps ({info.device_name} "
                                                              f"{info.firmware_version})", shaped)


# ------------------------------------------------------------------------------------ running


def goto_on_bench(bench, req: GotoRequest, progress: Callable[[int, int], None] | None = None) -> list[MoveResult]:
    """The moves on the connected bench, one recording each; MoveFailed / BenchFault after the
    results (``.results``) of all moves run so far, recordings kept."""
    from idmbench.experiment.runner import make_ready

    client = bench.client
    info = client.info or client.hello()
    req.check(int(info.optics_n), req.profile.device.travel_m if bench.emulator else None, float(info.max_amp_v))
    step_map = req.step_map or calibrate_on_bench(bench, CalibrationPlan(req.freq_hz))
    make_ready(client)
    client.upload_step_map(step_map)
    results: list[MoveResult] = []
    for i, target in enumerate(req.targets_m):
        msg = req.request(target, int(info.optics_n), info.fs_hz)
        client.configure_move(msg)  # the device checks travel, window and limits again (Nak: nothing moves)
        path = req.out_path(i)
        meta = {**req.meta(target, i + 1), "optics_n": info.optics_n,
                "source": f"idmbench goto ({info.device_name} {info.firmware_version})"}
        writer = RecordingWriter(path, meta, ("da_code", "word"), fs_hz=info.fs_hz) if path else None
        outcome = stream_move_run(
            client, msg.timeout_ticks + msg.hold_ticks, writer, progress,
            lambda words, kept, t=target: results + [_bench_result(client, words, t, info, step_map, kept, complete=False)])
        res = _bench_result(client, outcome.words, target, info, step_map, None, complete=True)
        if writer:
            res.out = writer.finalize(samples=len(outcome.words), status=res.status, reason=res.reason or "none",
                                      settle_time_s=res.settle_time_s, steps=res.steps, final_error_m=res.final_error_m)
        results.append(res)
        if res.status == "failed":
            err = MoveFailed(f"move {i + 1} to {fmt_m(target)} failed: {res.reason} after {res.steps} steps "
                             f"({res.samples / info.fs_hz:.3f} s); recording kept")
            err.results = results
            raise err
    return results


def _bench_result(client, words, target, info, step_map, kept, complete) -> MoveResult:
    counts, _ = decode_words(words)
    st = client.move_status()
    res = move_result(counts, target, int(info.optics_n), step_map.average_ticks, status_dict(st), info.fs_hz)
    res.out, res.complete = kept, complete
    return res


def simulate_goto(req: GotoRequest, substeps: int = 8, bench=None,
                  record: Callable[[int, np.ndarray, np.ndarray], None] | None = None,
                  stop_on_failure: bool = True) -> tuple[StepMap, list[MoveResult]]:
    """The same moves on the host model: exactly what the emulator records for ``req``.

    ``record(index, words, codes)`` receives each move's samples (the benchmark and tests use it).
    Like the bench, the moves stop at the first failed one unless ``stop_on_failure`` is False.
    """
    from idmbench.control import MoveController
    from idmbench.control.request import move_config
    from idmbench.model.bench import BenchModel

    profile = req.profile
    n = profile.sensor.optics_n
    bench = bench or BenchModel(profile, "idm", substeps)
    step_map = req.step_map or calibrate_on_model(profile, CalibrationPlan(req.freq_hz), bench)
    tables = step_map.tables(n)
    results = []
    for i, target in enumerate(req.targets_m):
        cfg = move_config(req.request(target, n), step_map)
        ctl = MoveController(cfg, tables)
        words, codes, st = run_move_on_model(ctl, bench.step, profile.faults)
        if record:
            record(i, words, codes)
        counts, _ = decode_words(words)
        res = move_result(counts, target, n, cfg.average_ticks, st)
        res.transitions = list(ctl.transitions)
        res.complete = st["reason"] != MoveFail.LASER_FAULT
        if req.out is not None:
            path = req.out_path(i)
            meta = {**req.meta(target, i + 1), "optics_n": n, "source": "idmbench goto --model (host model)"}
            w = RecordingWriter(path, meta, ("da_code", "word"))
            counts_m = counts_to_m(counts, n)
            w.append(codes_to_volts(codes), counts_m, da_code=codes, word=words)
            if res.complete:
                res.out = w.finalize(samples=len(words), status=res.status, reason=res.reason or "none",
                                     settle_time_s=res.settle_time_s, steps=res.steps, final_error_m=res.final_error_m)
            else:
                res.out = w.abandon("laser position word invalid (MSB = 0)")
        results.append(res)
        if res.status == "failed" and stop_on_failure:
            break
    return step_map, results


__all__ = ["GotoRequest", "MoveResult", "MoveFailed", "CalibrationPlan", "calibrate_on_model", "calibrate_on_bench",
           "goto_on_bench", "simulate_goto", "read_targets", "move_result"]
