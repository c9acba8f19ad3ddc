"""``idmbench goto --stage planar X Y THETA`` and ``idmbench calibrate steps --stage planar``.

The planar twin of :mod:`idmbench.experiment.goto` (what both share is
:mod:`idmbench.experiment.closed_loop`): nothing moves before a
:class:`PlanarGotoRequest` exists (a planar profile, a target inside the travel, windows of at
least one laser count in x, y and one theta count, sane times). On the bench the planar step
table is sent to the device (UploadPlanarStepMap), then the move is one device run
(ConfigurePlanarMove, Start, the samples streamed through ReadPlanar into a planar recording with
``# mode: goto``, PlanarMoveStatus). The host model runs the same controller on the host's
PlanarBenchModel and gives the emulator's recording bit for bit (tests/test_closed_loop_planar.py).

The figures of a move come from its recording: the final pose is the pose of the mean of the last
``average_ticks`` words of each axis, the error while holding the largest error of the
HOLD_AVERAGE_TICKS sliding means after settling.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np

from idmbench.errors import ConfigError
from idmbench.experiment.closed_loop import (
    DEFAULT_DWELL_S, DEFAULT_FREQ_HZ, DEFAULT_TIMEOUT_S, HOLD_AVERAGE_TICKS, MoveFailed, check_table_capacity,
    check_times_and_limits, check_tol_m, fmt_m, read_step_map_file, run_move_on_model, sliding_mean, status_dict,
    stream_move_run, stream_table_run,
)
from idmbench.model.constants import FS_HZ, V_MAX
from idmbench.model.drive import codes_to_volts
from idmbench.model.profile import DeviceProfile, ProfileError, load_profile
from idmbench.model.sensor import decode_words
from idmbench.protocol import ConfigurePlanarMove, MoveFail, MoveState
from idmbench.recording import PLANAR_EXTRA_COLUMNS, RecordingWriter, raw_columns

DEFAULT_TOL_M = 10e-9
DEFAULT_TOL_RAD = 2e-6


def fmt_rad(x: float | None) -> str:
    if x is None:
        return "-"
    a = abs(x)
    if a >= 1e-3:
        return f"{x * 1e3:.4g} mrad"
    return f"{x * 1e6:.4g} urad"


# ------------------------------------------------------------------------------------ the request


@dataclass(frozen=True)
class PlanarGotoRequest:
    """One planar closed-loop move, fully validated (SI units)."""

    target: tuple[float, float, float]  # x_m, y_m, theta_rad
    tol_m: float = DEFAULT_TOL_M
    tol_rad: float = DEFAULT_TOL_RAD
    dwell_s: float = DEFAULT_DWELL_S
    timeout_s: float = DEFAULT_TIMEOUT_S
    hold_s: float = 0.0
    max_amp_v: float = V_MAX
    freq_hz: float = DEFAULT_FREQ_HZ
    step_map: object | None = None  # a PlanarStepMap; None: measure it on the bench (or model) first
    step_map_file: str | None = None
    device_file: str | None = None
    profile: DeviceProfile = field(default_factory=DeviceProfile)
    out: Path | None = None

    @classmethod
    def from_options(cls, *, target, tol_m=DEFAULT_TOL_M, tol_rad=DEFAULT_TOL_RAD, dwell_s=DEFAULT_DWELL_S,
                     timeout_s=DEFAULT_TIMEOUT_S, hold_s=0.0, max_amp_v=V_MAX, freq_hz=None, step_map_file=None,
                     device_file=None, out=None, profile: DeviceProfile | None = None) -> "PlanarGotoRequest":
        """Validate everything before the bench is touched; ConfigError (one line) otherwise."""
        from idmbench.control.planar_stepmap import PlanarStepMap

        try:
            profile = profile or load_profile(device_file)
        except ProfileError as exc:
            raise ConfigError(str(exc)) from None
        if not profile.is_planar:
            raise ConfigError("--stage planar needs a planar device profile ([stage] kind = \"planar\"); "
                              "nothing moved")
        step_map, freq_hz = read_step_map_file(PlanarStepMap, step_map_file, freq_hz)
        req = cls(tuple(float(v) for v in target), float(tol_m), float(tol_rad), float(dwell_s), float(timeout_s),
                  float(hold_s), float(max_amp_v), freq_hz, step_map, step_map_file, device_file, profile,
                  Path(out) if out else None)
        req.check(profile.sensor.optics_n, profile.device.travel_m, profile.device.max_amp_v)
        if req.out is not None:
            from idmbench.experiment.bench import check_writable

            check_writable(req.out)
        return req

    def check(self, optics_n: int, travel_m: float | None, max_amp_v: float) -> None:
        """Refuse (ConfigError, one line) what the bench could not do."""
        from idmbench.control.planar_controller import MAX_TARGET_THETA_RAD, theta_count_rad

        if len(self.target) != 3 or not all(math.isfinite(v) for v in self.target):
            raise ConfigError("the planar target is three finite numbers: X Y THETA")
        x, y, th = self.target
        if travel_m is not None and max(abs(x), abs(y)) > travel_m:
            raise ConfigError(f"target ({fmt_m(x)}, {fmt_m(y)}) beyond the travel +-{fmt_m(travel_m)} of the device "
                              f"profile; nothing moved")
        if abs(th) > MAX_TARGET_THETA_RAD:
            raise ConfigError(f"target theta {fmt_rad(th)} beyond +-{fmt_rad(MAX_TARGET_THETA_RAD)}; nothing moved")
        check_tol_m(self.tol_m, optics_n)
        one_rad = theta_count_rad(optics_n, self.profile.planar_laser)
        if not (math.isfinite(self.tol_rad) and self.tol_rad >= one_rad):
            raise ConfigError(f"--tol-theta {fmt_rad(self.tol_rad)} is below one theta count ({fmt_rad(one_rad)}: "
                              f"a count over the {fmt_m(self.profile.planar_laser.baseline_m)} baseline); nothing moved")
        check_times_and_limits(self, max_amp_v)

    def request(self, fs_hz: float = FS_HZ) -> ConfigurePlanarMove:
        ticks = lambda s: int(round(s * fs_hz))  # noqa: E731
        x, y, th = self.target
        return ConfigurePlanarMove(target_x_m=x, target_y_m=y, target_theta_rad=th, tol_m=self.tol_m,
                                   tol_rad=self.tol_rad, dwell_ticks=ticks(self.dwell_s),
                                   timeout_ticks=max(1, ticks(self.timeout_s)), hold_ticks=ticks(self.hold_s),
                                   max_amp_v=self.max_amp_v, freq_hz=self.freq_hz)

    def meta(self) -> dict:
        x, y, th = self.target
        return {"mode": "goto", "setup": "planar", "fs_hz": int(FS_HZ), "target_x_m": repr(x), "target_y_m": repr(y),
                "target_theta_rad": repr(th), "tol_m": repr(self.tol_m), "tol_rad": repr(self.tol_rad),
                "dwell_s": self.dwell_s, "timeout_s": self.timeout_s, "hold_s": self.hold_s,
                "max_amp_v": self.max_amp_v, "freq_hz": self.freq_hz, "step_map": self.step_map_file or "measured now"}


# ------------------------------------------------------------------------------------ results


@dataclass
class PlanarMoveResult:
    """One planar move, as its recording shows it (SI units)."""

    target: tuple[float, float, float]
    status: str
    reason: str
    final_error_m: float | None  # hypot(ex, ey) of the final pose (target minus pose)
    final_error_xy_m: tuple[float, float] | None
    final_error_rad: float | None
    settle_time_s: float | None
    steps: int
    max_error_while_holding_m: float | None
    max_error_while_holding_rad: float | None
    samples: int
    out: Path | None = None
    transitions: list | None = None
    complete: bool = True

    def as_json(self) -> dict:
        d = {"stage": "planar", "target": {"x_m": self.target[0], "y_m": self.target[1], "theta_rad": self.target[2]}}
        for k in ("status", "reason", "final_error_m"):
            d[k] = getattr(self, k)
        d["final_error_x_m"], d["final_error_y_m"] = self.final_error_xy_m or (None, None)
        for k in ("final_error_rad", "settle_time_s", "steps", "max_error_while_holding_m",
                  "max_error_while_holding_rad", "samples", "complete"):
            d[k] = getattr(self, k)
        d["out"] = str(self.out) if self.out else None
        if self.transitions is not None:
            d["transitions"] = [{"state": s, "t_s": t / FS_HZ} for s, t in self.transitions]
        return d


def planar_move_result(counts: np.ndarray, target, optics_n: int, geometry, average_ticks: int, status: dict,
                       fs_hz: float = FS_HZ) -> PlanarMoveResult:
    """Figures of one planar move from its recorded counts (n, 3) and the device's status (a dict)."""
    from idmbench.model.planar_sensor import counts_to_pose

    tgt = np.asarray(target, dtype=np.float64)
    state, reason = MoveState(status["state"]), MoveFail(status["reason"])
    settled = status["settled_tick"] if status["settled"] else None
    final = final_xy = final_rad = None
    if len(counts) >= average_ticks:
        e = tgt - counts_to_pose(np.asarray(counts[-average_ticks:], dtype=np.float64).mean(axis=0)[None], geometry,
                                 optics_n)[0]
        final, final_xy, final_rad = float(math.hypot(e[0], e[1])), (float(e[0]), float(e[1])), float(e[2])
    hold_m = hold_rad = None
    if settled is not None and len(counts) - settled >= HOLD_AVERAGE_TICKS:
        means = np.column_stack([sliding_mean(counts[settled:, a], HOLD_AVERAGE_TICKS) for a in range(3)])
        e = tgt[None, :] - counts_to_pose(means, geometry, optics_n)
        hold_m, hold_rad = float(np.max(np.hypot(e[:, 0], e[:, 1]))), float(np.max(np.abs(e[:, 2])))
    return PlanarMoveResult(tuple(float(v) for v in tgt), state.name.lower(),
                            "" if reason == MoveFail.NONE else reason.name.lower(), final, final_xy, final_rad,
                            None if settled is None else settled / fs_hz, int(status["steps"]), hold_m, hold_rad,
                            len(counts))


# ------------------------------------------------------------------------------------ calibration


@dataclass(frozen=True)
class PlanarCalibrationPlan:
    freq_hz: float = DEFAULT_FREQ_HZ
    settle_ticks: int = 40
    average_ticks: int = 32

    def table(self):
        from idmbench.control.planar_calibrate import planar_calibration_table

        return planar_calibration_table(self.freq_hz, self.settle_ticks, self.average_ticks)

    def analyse(self, counts, readings, optics_n: int, geometry, source: str):
        from idmbench.control.planar_calibrate import analyse_planar

        return analyse_planar(counts, readings, self.freq_hz, optics_n, geometry, self.settle_ticks,
                              self.average_ticks, meta={"source": source})


def calibrate_planar_on_model(profile: DeviceProfile, plan: PlanarCalibrationPlan, bench=None):
    """The planar step table measured on the host model (a fresh bench unless ``bench`` is given)."""
    from idmbench.model.planar_bench import PlanarBenchModel

    table, readings = plan.table()
    bench = bench or PlanarBenchModel(profile)
    bench.reset()  # as a device run starts from rest
    counts = bench.step(table)
    return plan.analyse(counts, readings, profile.sensor.optics_n, profile.planar_laser,
                        f"idmbench calibrate steps --stage planar --model ({profile.source})")


def calibrate_planar_on_bench(bench, plan: PlanarCalibrationPlan, geometry, out_csv: Path | None = None):
    """The planar step table measured on the connected bench: one three-channel table run."""
    from idmbench.experiment.runner import make_ready
    from idmbench.model.planar_drive import ChannelSpec, PlanarDriveSpec

    client = bench.client
    info = client.info or client.hello()
    table, readings = plan.table()
    check_table_capacity(table, info)
    spec = PlanarDriveSpec(tuple(ChannelSpec("table", table=table[:, ch].tobytes()) for ch in range(3)), cycles=1)
    meta = {"mode": "calibrate_steps", "setup": "planar", "fs_hz": int(info.fs_hz), "optics_n": info.optics_n,
            "wave": "table", "freq_hz": plan.freq_hz, "settle_ticks": plan.settle_ticks}
    writer = RecordingWriter(out_csv, meta, PLANAR_EXTRA_COLUMNS, fs_hz=info.fs_hz, stage="planar") if out_csv else None
    make_ready(client)
    client.configure_planar(spec, info.fs_hz)
    counts = stream_table_run(client, len(table), writer, planar=True, geometry=geometry)
    return plan.analyse(counts, readings, int(info.optics_n), geometry,
                        f"idmbench calibrate steps --stage planar ({info.device_name} {info.firmware_version})")


# ------------------------------------------------------------------------------------ running


def _write(req: PlanarGotoRequest, words, codes, res: PlanarMoveResult, source: str, optics_n: int) -> Path:
    from idmbench.model.planar_sensor import counts_to_pose

    meta = {**req.meta(), "optics_n": optics_n, "source": source}
    w = RecordingWriter(req.out, meta, PLANAR_EXTRA_COLUMNS, stage="planar")
    counts, _ = decode_words(words)
    w.append_planar(codes_to_volts(codes), counts_to_pose(counts, req.profile.planar_laser, optics_n),
                    **raw_columns(words, codes))
    if res.complete:
        return w.finalize(**_final_meta(res))
    return w.abandon("laser position word invalid (MSB = 0)")


def _final_meta(res: PlanarMoveResult) -> dict:
    return {"samples": res.samples, "status": res.status, "reason": res.reason or "none",
            "settle_time_s": res.settle_time_s, "steps": res.steps, "final_error_m": res.final_error_m,
            "final_error_rad": res.final_error_rad}


def simulate_planar_goto(req: PlanarGotoRequest, bench=None,
                         record: Callable[[np.ndarray, np.ndarray], None] | None = None):
    """The move on the host model: exactly what the emulator records for ``req``.
    Returns ``(step_map, result)``; ``record(words, codes)`` receives the samples."""
    from idmbench.control.planar_controller import PlanarMoveController
    from idmbench.control.request import planar_move_config
    from idmbench.model.planar_bench import PlanarBenchModel
    from idmbench.model.planar_sensor import AXES

    profile = req.profile
    n = profile.sensor.optics_n
    bench = bench or PlanarBenchModel(profile)
    step_map = req.step_map or calibrate_planar_on_model(profile, PlanarCalibrationPlan(req.freq_hz), bench)
    cfg = planar_move_config(req.request(), step_map, n, profile.planar_laser)
    ctl = PlanarMoveController(cfg, step_map.tables())
    words, codes, st = run_move_on_model(ctl, bench.step, profile.faults, AXES.index(profile.faults.beam_block_axis))
    if record:
        record(words, codes)
    counts, _ = decode_words(words)
    res = planar_move_result(counts, req.target, n, profile.planar_laser, cfg.average_ticks, st)
    res.transitions = list(ctl.transitions)
    res.complete = st["reason"] != MoveFail.LASER_FAULT
    if req.out is not None:
        res.out = _write(req, words, codes, res, "idmbench goto --stage planar --model (host model)", n)
    return step_map, res


def planar_goto_on_bench(bench, req: PlanarGotoRequest, progress: Callable[[int, int], None] | None = None):
    """The move on the connected planar bench, recorded; MoveFailed / BenchFault (``.results``) if it
    failed, the recording kept."""
    from idmbench.experiment.runner import make_ready
    from idmbench.protocol import Stage

    client = bench.client
    info = client.info or client.hello()
    if info.stage != Stage.PLANAR:
        raise ConfigError("--stage planar: the connected device is a linear stage; nothing moved")
    req.check(int(info.optics_n), req.profile.device.travel_m if bench.emulator else None, float(info.max_amp_v))
    geometry = req.profile.planar_laser
    step_map = req.step_map or calibrate_planar_on_bench(bench, PlanarCalibrationPlan(req.freq_hz), geometry)
    make_ready(client)
    client.upload_planar_step_map(step_map)
    msg = req.request(info.fs_hz)
    client.configure_planar_move(msg)  # the device checks travel, windows and limits again
    meta = {**req.meta(), "optics_n": info.optics_n,
            "source": f"idmbench goto --stage planar ({info.device_name} {info.firmware_version})"}
    writer = (RecordingWriter(req.out, meta, PLANAR_EXTRA_COLUMNS, fs_hz=info.fs_hz, stage="planar")
              if req.out else None)
    outcome = stream_move_run(client, msg.timeout_ticks + msg.hold_ticks, writer, progress,
                              lambda words, kept: [_bench_result(client, words, req, info, step_map, kept, False)],
                              planar=True, geometry=geometry)
    res = _bench_result(client, outcome.words, req, info, step_map)
    if writer:
        res.out = writer.finalize(**_final_meta(res))
    if res.status == "failed":
        err = MoveFailed(f"planar move failed: {res.reason} after {res.steps} steps "
                         f"({res.samples / info.fs_hz:.3f} s); recording kept")
        err.results = [res]
        raise err
    return res


def _bench_result(client, words, req, info, step_map, kept: Path | None = None,
                  complete: bool = True) -> PlanarMoveResult:
    counts, _ = decode_words(words)
    res = planar_move_result(counts, req.target, int(info.optics_n), req.profile.planar_laser,
                             step_map.average_ticks, status_dict(client.planar_move_status()), info.fs_hz)
    res.out, res.complete = kept, complete
    return res


__all__ = ["PlanarGotoRequest", "PlanarMoveResult", "PlanarCalibrationPlan", "calibrate_planar_on_model",
           "calibrate_planar_on_bench", "simulate_planar_goto", "planar_goto_on_bench", "planar_move_result"]
