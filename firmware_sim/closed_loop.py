"""Closed-loop moves on the emulated DSP: the move controller in the 20 kHz interrupt.

:class:`ClosedLoopCore` is the DSP core (:class:`~firmware_sim.dsp.DspCore`) that can also run
a move: per tick it reads the laser word (valid bit first), gives it to the controller and
writes the controller's DA code (idmbench/control/controller.py). Ticks are run in chunks up to
the controller's next decision, which gives exactly the per-tick result (idmbench/control/loop.py).
Unlike a waveform run, a move does not reset the bench: it starts where the slider is.

:class:`ClosedLoopRequests` holds the device session's handlers of the closed-loop messages
(UploadStepMap, SetStepShape, ConfigureMove, GetMoveStatus on the linear stage; UploadPlanarStepMap,
ConfigurePlanarMove, GetPlanarMoveStatus on the planar one; Start and Stop are the session's own).
A planar move runs the planar controller (idmbench/control/planar_controller.py) on the
PlanarBenchModel: three words and three codes per tick, an invalid word on any axis ends it.
"""

from __future__ import annotations

import math
from dataclasses import replace

from idmbench.control import MoveConfig, MoveController
from idmbench.control.loop import MoveLoop
from idmbench.control.planar_controller import MAX_TARGET_THETA_RAD as MAX_THETA_RAD
from idmbench.control.planar_controller import PlanarMoveConfig, PlanarMoveController
from idmbench.control.planar_stepmap import PlanarStepMap
from idmbench.control.request import move_config, planar_move_config
from idmbench.control.stepmap import StepMap, StepMapError, StepTables
from idmbench.control.steps import period_ticks
from idmbench.model.bench import BenchModel
from idmbench.model.constants import count_m
from idmbench.protocol import (
    Ack,
    ConfigureMove,
    ConfigurePlanarMove,
    DeviceState,
    ErrorCode,
    GetMoveStatus,
    GetPlanarMoveStatus,
    MoveFail,
    MoveState,
    MoveStatus,
    Nak,
    PlanarMoveStatus,
    SetStepShape,
    UploadPlanarStepMap,
    UploadStepMap,
)

from firmware_sim.dsp import DEFAULT_SUBSTEPS, DspCore, RunState


class ClosedLoopCore(DspCore):
    """The DSP core with closed-loop moves besides waveform runs."""

    def __init__(self, profile, substeps: int | None = None, camera_store=None):
        super().__init__(profile, substeps, camera_store)
        self.move: MoveConfig | None = None  # configured move (None: a waveform run is configured)
        self.tables: StepTables | None = None
        self.controller: MoveController | None = None  # the move running or last run
        self._loop: MoveLoop | None = None

    def configure(self, spec, setup: str) -> None:
        super().configure(spec, setup)
        self.move = None

    def configure_move(self, cfg, tables) -> None:
        """A MoveConfig with StepTables (linear stage), or a PlanarMoveConfig with PlanarStepTables."""
        self.spec = None
        self.move, self.tables = cfg, tables
        if self.planar:
            if self._bench is None:
                from idmbench.model.planar_bench import PlanarBenchModel

                self._bench = PlanarBenchModel(self.profile, self.substeps, self.fs_hz)
            self.setup = "planar"
            return
        if self._bench is None or self._bench.setup != "idm":
            self._bench = BenchModel(self.profile, "idm", self.substeps or DEFAULT_SUBSTEPS, self.fs_hz)
        self.setup = "idm"

    def start(self) -> None:
        if self.move is None:
            self.controller = self._loop = None
            super().start()
            return
        self.buffer.clear()
        if isinstance(self.move, PlanarMoveConfig):
            self.controller = PlanarMoveController(self.move, self.tables)
        else:
            self.controller = MoveController(self.move, self.tables)
        self._loop = MoveLoop(self.controller, self._bench.step, self._block_tick,
                              self._block_axis if self.planar else None)
        self.run = RunState(total_ticks=self.move.timeout_ticks + self.move.hold_ticks)
        self.running = True

    def stop(self, reason: str = "aborted") -> None:
        if self.controller is not None and self.running:
            self.controller.abort()
        super().stop(reason)

    def advance(self, max_ticks: int) -> int:
        if self._loop is None:
            return super().advance(max_ticks)
        if not self.running:
            return 0
        n = min(int(max_ticks), self.buffer.free)
        if n <= 0:
            return 0
        words, codes = self._loop.advance(n)
        self.buffer.append(words, codes)
        ctl = self.controller
        self.run.tick = ctl.tick
        self.last_code = ctl.code() if ctl.width == 1 else ctl.code().tolist()
        if ctl.finished:
            self.running = False
            self.last_code = 0
            if ctl.reason == MoveFail.LASER_FAULT:
                self.run.fault, self.run.fault_tick = "laser_invalid", ctl.tick
        return len(words)


class ClosedLoopRequests:
    """Mixed into the device session: ``self.core`` is a ClosedLoopCore, ``self.state`` the DeviceState."""

    step_map: StepMap | None = None
    planar_step_map: PlanarStepMap | None = None

    def _move_refusal(self, planar: bool = False):
        if self.profile.is_planar != planar:
            return Nak(ErrorCode.BAD_STATE, "a planar stage: use the planar move messages" if self.profile.is_planar
                       else "a linear stage: the planar move messages need a planar device")
        if self.state == DeviceState.RUNNING:
            return Nak(ErrorCode.BUSY, "running: Stop first")
        if self.state == DeviceState.FAULT:
            return Nak(ErrorCode.FAULT_ACTIVE, "fault active: ClearFault first")
        return None

    def _on_UploadStepMap(self, msg: UploadStepMap):
        if (refused := self._move_refusal()) is not None:
            return refused
        try:
            self.step_map = StepMap(msg.amp_v, msg.forward_m, msg.backward_m, msg.freq_hz, msg.settle_ticks,
                                    msg.average_ticks)
            period_ticks(msg.freq_hz, self.core.fs_hz)
        except (StepMapError, ValueError) as exc:
            return Nak(ErrorCode.BAD_PARAMETER, str(exc)[:200])
        return Ack()

    def _on_SetStepShape(self, msg: SetStepShape):
        if (refused := self._move_refusal()) is not None:
            return refused
        if self.step_map is None:
            return Nak(ErrorCode.NOT_CONFIGURED, "no step map: UploadStepMap first")
        try:
            self.step_map = replace(self.step_map, shaper_half_ticks=int(msg.shaper_half_ticks),
                                    shaped_forward_m=msg.forward_m, shaped_backward_m=msg.backward_m)
        except StepMapError as exc:
            return Nak(ErrorCode.BAD_PARAMETER, str(exc)[:200])
        return Ack()

    def _on_ConfigureMove(self, msg: ConfigureMove):
        if (refused := self._move_refusal()) is not None:
            return refused
        m = self.step_map
        if m is None:
            return Nak(ErrorCode.NOT_CONFIGURED, "no step map: UploadStepMap first")
        d = self.profile.device
        travel_counts = d.travel_m / count_m(self.profile.sensor.optics_n)
        if abs(msg.target_counts) > travel_counts:
            return Nak(ErrorCode.OUT_OF_RANGE, f"target {msg.target_counts:.0f} counts beyond the travel "
                                               f"+-{travel_counts:.0f} counts ({d.travel_m:g} m)")
        if not 0 < msg.max_amp_v <= d.max_amp_v:
            return Nak(ErrorCode.OUT_OF_RANGE, f"max_amp_v {msg.max_amp_v:g} outside (0, {d.max_amp_v:g}] V")
        try:
            cfg = move_config(msg, m, self.core.fs_hz)
        except ValueError as exc:
            return Nak(ErrorCode.BAD_PARAMETER, str(exc)[:200])
        self.core.configure_move(cfg, m.tables(self.profile.sensor.optics_n))
        self.state = DeviceState.CONFIGURED
        return Ack()

    def _on_GetMoveStatus(self, msg: GetMoveStatus):
        ctl = self.core.controller
        if ctl is None or isinstance(ctl, PlanarMoveController):
            return MoveStatus(MoveState.NONE, MoveFail.NONE, 0, 0, 0, 0.0, 0, 0, 0.0)
        s = ctl.status()
        err = s["last_error_counts"]
        return MoveStatus(MoveState(s["state"]), MoveFail(s["reason"]), s["state_tick"], s["tick"], s["steps"],
                          0.0 if math.isnan(err) else float(err), int(s["settled_tick"] >= 0),
                          max(0, s["settled_tick"]), float(s["max_hold_error_counts"]))

    # -- the planar stage ---------------------------------------------------------------------------
    def _on_UploadPlanarStepMap(self, msg: UploadPlanarStepMap):
        if (refused := self._move_refusal(planar=True)) is not None:
            return refused
        n = len(msg.amp_v)
        if len(msg.coarse) != 24 or len(msg.single) != 24 * n:
            return Nak(ErrorCode.BAD_PARAMETER, f"planar step table: coarse needs 24 values, single 24 x {n}")
        try:
            self.planar_step_map = PlanarStepMap(msg.coarse_amp_v, msg.coarse, msg.amp_v, msg.single, msg.freq_hz,
                                                 msg.settle_ticks, msg.average_ticks, msg.coarse_cycles)
            period_ticks(msg.freq_hz, self.core.fs_hz)
        except (StepMapError, ValueError) as exc:
            return Nak(ErrorCode.BAD_PARAMETER, str(exc)[:200])
        return Ack()

    def _on_ConfigurePlanarMove(self, msg: ConfigurePlanarMove):
        if (refused := self._move_refusal(planar=True)) is not None:
            return refused
        m = self.planar_step_map
        if m is None:
            return Nak(ErrorCode.NOT_CONFIGURED, "no planar step table: UploadPlanarStepMap first")
        d = self.profile.device
        if max(abs(msg.target_x_m), abs(msg.target_y_m)) > d.travel_m:
            return Nak(ErrorCode.OUT_OF_RANGE, f"target ({msg.target_x_m:g}, {msg.target_y_m:g}) m beyond the travel "
                                               f"+-{d.travel_m:g} m")
        if abs(msg.target_theta_rad) > MAX_THETA_RAD:
            return Nak(ErrorCode.OUT_OF_RANGE, f"target theta {msg.target_theta_rad:g} rad beyond +-{MAX_THETA_RAD:g} rad")
        if not 0 < msg.max_amp_v <= d.max_amp_v:
            return Nak(ErrorCode.OUT_OF_RANGE, f"max_amp_v {msg.max_amp_v:g} outside (0, {d.max_amp_v:g}] V")
        try:
            cfg = planar_move_config(msg, m, self.profile.sensor.optics_n, self.profile.planar_laser, self.core.fs_hz)
        except ValueError as exc:
            return Nak(ErrorCode.BAD_PARAMETER, str(exc)[:200])
        self.core.configure_move(cfg, m.tables())
        self.state = DeviceState.CONFIGURED
        return Ack()

    def _on_GetPlanarMoveStatus(self, msg: GetPlanarMoveStatus):
        ctl = self.core.controller
        if not isinstance(ctl, PlanarMoveController):
            return PlanarMoveStatus(MoveState.NONE, MoveFail.NONE, 0, 0, 0, 0.0, 0.0, 0.0, 0, 0, 0.0, 0.0)
        s = ctl.status()
        err = [0.0 if math.isnan(v) else float(v) for v in s["last_error"]]
        return PlanarMoveStatus(MoveState(s["state"]), MoveFail(s["reason"]), s["state_tick"], s["tick"], s["steps"],
                                *err, int(s["settled_tick"] >= 0), max(0, s["settled_tick"]),
                                float(s["max_hold_error_m"]), float(s["max_hold_error_rad"]))
