"""``idmbench.Bench``: a connected bench (real, or the emulator started for it) for Python callers."""

from __future__ import annotations

import contextlib
import dataclasses
import os
from pathlib import Path
from typing import Any, Sequence

from idmbench.api.progress import Progress
from idmbench.api.results import (
    BalanceResult,
    CalibrationResult,
    GotoResult,
    IdentifyResult,
    PlanarGotoResult,
    RunResult,
)
from idmbench.errors import BenchFault, ConfigError, IdmbenchError, UnknownOption

RUN_KEYWORDS = ("wave", "amp", "freq", "duty", "cycles", "hold", "table", "setup", "out", "plot", "max_amp",
                "max_freq", "stage", "move", "lag", "ch", "raw_phases", "camera", "camera_out")
"""What :meth:`Bench.run` takes: ``idmbench run``'s options without their dashes (the device,
port, link and camera folder belong to :meth:`Bench.open`)."""

class Bench:
    """A connected bench: open with :meth:`Bench.open` (a context manager).

    Attributes: ``url`` (the port or pyserial URL, or the emulator's pty), ``emulated`` (True when
    the emulator was started for this bench), ``stage`` (``linear`` or ``planar``, from the
    device's HELLO), ``device`` (the device's HELLO as a dict: name, firmware, fs_hz, limits ...).
    """

    def __init__(self, inner, stack: contextlib.ExitStack, device_file: str | None, camera_dir: str | None):
        self._inner = inner  # idmbench.experiment.bench.Bench, what the CLI uses
        self._stack = stack
        self._device_file = device_file
        self._camera_dir = camera_dir
        self.url: str = inner.url
        self.emulated: bool = inner.emulator is not None
        self.device: dict = inner.device_info()
        self.stage: str = self.device["stage"]
        self._closed = False
        self.last_position_m: float | None = None
        """The laser's reading at the end of the latest closed-loop move (m; None before one)."""
        self.last_pose: tuple[float, float, float] | None = None
        """The planar stage: the laser's pose (x_m, y_m, theta_rad) at the end of the latest move."""

    # ------------------------------------------------------------------------------ lifetime
    @classmethod
    def open(cls, port: str | None = None, device: str | os.PathLike | None = None, link: str = "serial",
             stage: str | None = None, *, realtime: bool = False, camera_dir: str | os.PathLike | None = None,
             can_interface: str | None = None, channel: str | None = None, bitrate: int | None = None,
             fd: bool | None = None, data_bitrate: int | None = None, stall_s: float = 1.0) -> "Bench":
        """Connect to ``port``, or (``port=None``) start the emulator and connect to it.

        port : a device path (``/dev/ttyUSB0``) or a pyserial URL (``socket://host:4000``); None
            starts ``firmware-sim`` over a pty (stopped again on :meth:`close`)
        device : device profile TOML of the started emulator (and of the model checks: travel,
            planar geometry, camera exposure); None: the nominal bench
        link : ``serial`` or ``can`` (python-can: ``can_interface``, ``channel``, ``bitrate`` and
            ``data_bitrate`` in bit/s, ``fd``; without a channel the emulator is started as an
            SLCAN adapter)
        stage : ``planar`` starts the emulator as the nominal planar stage (no device file needed)
        realtime : the started emulator paces its ticks to the wall clock
        camera_dir : the planar stage's camera: the folder it leaves its frames in (the started
            emulator gets a camera writing there); needed for ``run(camera=FPS)``
        stall_s : seconds of silence before the link is probed (see idmbench.client)

        Use it as a context manager: on leaving the block, normally or by an exception (Ctrl-C
        included), a running run is stopped, the drive set to 0 V, the link closed and a started
        emulator stopped. Raises ConfigError (bad arguments, nothing started) or LinkError.
        """
        from idmbench.experiment.bench import open_bench

        if stage not in (None, "linear", "planar"):
            raise ConfigError(f"stage {stage!r}: expected linear or planar")
        device_file = os.fspath(device) if device is not None else None
        folder = os.fspath(camera_dir) if camera_dir is not None else None
        stack = contextlib.ExitStack()
        try:
            inner = stack.enter_context(open_bench(
                port=port, device_file=device_file, realtime=realtime, stall_s=stall_s, link=link,
                can_interface=can_interface, channel=channel, bitrate=bitrate, fd=fd, data_bitrate=data_bitrate,
                stage=stage if stage == "planar" else None, camera_dir=folder if port is None else None))
            return cls(inner, stack, device_file, folder)
        except BaseException:
            stack.close()
            raise

    def close(self) -> None:
        """Stop a run still going (drive to 0 V), close the link, stop a started emulator. Idempotent."""
        if self._closed:
            return
        self._closed = True
        try:
            from idmbench.protocol import DeviceState

            client = self._inner.client
            if client.status().state == DeviceState.RUNNING:
                client.stop()
        except (IdmbenchError, OSError):
            pass  # the link is gone already; the device's watchdog stops a run that lost its host
        finally:
            self._stack.close()

    def __enter__(self) -> "Bench":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def __repr__(self) -> str:
        state = "closed" if self._closed else ("emulator at " if self.emulated else "") + self.url
        return f"<idmbench.Bench {self.stage} {self.device.get('name', '?')} ({state})>"

    @property
    def raw(self):
        """The library's bench (:class:`idmbench.experiment.bench.Bench`: its ``client`` speaks the protocol)."""
        return self._inner

    def _check_open(self) -> None:
        if self._closed:
            raise ConfigError("the bench is closed (open it again with idmbench.Bench.open)")

    # ------------------------------------------------------------------------------ runs
    def run(self, *, progress=None, **options: Any) -> RunResult:
        """Run a waveform and record the laser: ``idmbench run`` with its options as keywords.

        wave : sawtooth (default), triangle, square, sine or table
        amp : amplitude at the piezo, V (100); freq : Hz (300); duty : rise fraction (0.95 forward,
            0.05 backward); cycles : number of periods (40); hold : s at 0 V after them (0.005)
        table : DA codes file for ``wave="table"``; setup : ``idm`` (slider measured) or ``piezo``
        out : the recording CSV (default ``runs/<time>-run-<wave>.csv``); plot : also write the
            graph (.png/.svg/.pdf); max_amp, max_freq : host safety limits (V, Hz)
        stage : ``linear`` / ``planar`` (default: the device's); planar only: move (``+y``, ``30``,
            ``cw`` ...), lag (cycles), ch (``"1:sawtooth,amp=80"`` or a list of them),
            raw_phases, camera (frames per second, needs ``Bench.open(camera_dir=...)``), camera_out
        progress : see :mod:`idmbench.api.progress` (done/total in ticks)

        Everything is validated before the bench moves (ConfigError; an unknown keyword is an
        UnknownOption naming it). On a device fault :class:`~idmbench.errors.BenchFault` is raised
        with ``.result`` (a RunResult, ``complete`` False; the partial recording is kept); Ctrl-C
        raises Interrupted (drive at 0 V, samples kept).
        """
        from idmbench.experiment.options import (
            check_camera_options,
            from_keywords,
            request_from_options,
        )

        self._check_open()
        kw = from_keywords(options, RUN_KEYWORDS, "Bench.run")
        kw["device_file"] = self._device_file
        kw["stage"] = kw["stage"] or self.stage
        if kw["camera_fps"] is not None:
            if self._camera_dir is None:
                raise ConfigError("run(camera=...) needs a camera: open the bench with "
                                  "idmbench.Bench.open(..., camera_dir=FOLDER)")
            kw["camera_dir"] = self._camera_dir
        check_camera_options(kw, port=None if self.emulated else self.url)
        req = request_from_options(kw, "run")
        with Progress(progress, "running") as prog:
            try:
                result = self._inner.run(req, progress=prog.ticks())
            except BenchFault as fault:
                if getattr(fault, "result", None) is not None:
                    fault.result = RunResult(fault.result.as_json(), fault.result)
                raise
        return RunResult(result.as_json(), result)

    def goto(self, *targets: float | str, target: float | str | Sequence[float | str] | None = None,
             targets_file: str | os.PathLike | None = None, tol: float | str = 5e-9, dwell: float | str = 0.05,
             timeout: float | str = 5.0, hold: float | str = 0.0, max_amp: float = 100.0, freq: float | None = None,
             map=None, out: str | os.PathLike | None = None, progress=None) -> GotoResult:
        """Closed-loop moves to each target on the laser, in order: ``idmbench goto``.

        targets, target : lengths in m (floats) or with a unit (``"12.5um"``, ``"-3mm"``)
        targets_file : a file of targets, one per line (the CLI's ``--targets``)
        tol : window half-width (m or ``"5nm"``, >= one laser count); dwell : time inside the window
            before the move counts as settled (s or ``"50ms"``); timeout : the move fails if not
            settled by then; hold : keep holding this long after settling
        max_amp : largest step amplitude, V; freq : step frequency, Hz (default: the map's, else 500)
        map : the step-size map: a CSV file (``idmbench calibrate steps``), a StepMap, or the result of
            :meth:`calibrate_steps`; None: measured on the bench first (every call)
        out : recording CSV (several targets: NAME-001.csv ...; default ``runs/<time>-goto.csv``)

        Returns a GotoResult (one target: its move's fields; several: ``moves``, ``settled``,
        ``max_abs_final_error_m``). A failed move raises MoveFailed with ``.result`` (the moves so far).
        """
        self._check_open()
        try:
            from idmbench.experiment.goto import (
                GotoRequest,
                MoveFailed,
                goto_on_bench,
                read_targets,
            )
        except ImportError:
            raise ConfigError("goto: this idmbench has no closed-loop control (idmbench.experiment.goto)") from None
        values = [_length(t, "target") for t in targets]
        if target is not None:
            values += [_length(t, "target") for t in ([target] if isinstance(target, (str, int, float)) else target)]
        if targets_file is not None:
            values += read_targets(os.fspath(targets_file))
        if not values:
            raise ConfigError("goto: give a target (bench.goto(12.5e-6) or bench.goto('12.5um'))")
        from idmbench.experiment.options import timestamp

        given, step_map_file, freq = _step_map_option(map, freq)
        req = GotoRequest.from_options(
            targets_m=values, tol_m=_length(tol, "tol"), dwell_s=_duration(dwell, "dwell"),
            timeout_s=_duration(timeout, "timeout"), hold_s=_duration(hold, "hold"), max_amp_v=max_amp,
            freq_hz=freq, step_map_file=step_map_file, device_file=self._device_file,
            out=os.fspath(out) if out is not None else os.path.join("runs", f"{timestamp()}-goto.csv"))
        if given is not None:
            req = dataclasses.replace(req, step_map=given)
        with Progress(progress, "moving") as prog:
            try:
                results = goto_on_bench(self._inner, req, progress=prog.ticks())
            except (MoveFailed, BenchFault) as exc:
                if getattr(exc, "results", None):
                    exc.result = GotoResult(goto_json(exc.results), exc.results)
                raise
        last = results[-1]
        if last.final_error_m is not None:
            self.last_position_m = last.target_m + last.final_error_m
        return GotoResult(goto_json(results), results)

    def goto_planar(self, x: float | str, y: float | str, theta: float | str, *, tol: float | str = 10e-9,
                    tol_theta: float | str = 2e-6, dwell: float | str = 0.05, timeout: float | str = 5.0,
                    hold: float | str = 0.0, max_amp: float = 100.0, freq: float | None = None, map=None,
                    out: str | os.PathLike | None = None, progress=None) -> PlanarGotoResult:
        """A closed-loop move of the planar stage to (x, y, theta): ``idmbench goto --stage planar``.

        x, y : lengths in m or with a unit (``"20um"``); theta : rad or with a unit (``"100urad"``,
        ``"0.01deg"``); tol : the window's radius in x, y (m or ``"10nm"``); tol_theta : its
        half-width in theta (rad or ``"2urad"``); dwell, timeout, hold : s or with a unit
        map : the planar step table (a CSV of ``idmbench calibrate steps --stage planar``, or a
            PlanarStepMap); None: measured on the bench first (every call)
        Returns a PlanarGotoResult; a failed move raises MoveFailed with ``.result``.
        """
        self._check_open()
        from idmbench.experiment.bench import planar_profile
        from idmbench.experiment.goto import MoveFailed
        from idmbench.experiment.options import timestamp
        from idmbench.experiment.planar_goto import PlanarGotoRequest, planar_goto_on_bench
        from idmbench.units import parse_angle

        def angle(v, what):
            if isinstance(v, str):
                return parse_angle(v, what)
            if isinstance(v, bool) or not isinstance(v, (int, float)):
                raise UnknownOption(f"{what}: expected an angle in rad or a string with a unit ('100urad'), got {v!r}")
            return float(v)

        given, step_map_file, freq = _step_map_option(map, freq)
        req = PlanarGotoRequest.from_options(
            target=(_length(x, "x"), _length(y, "y"), angle(theta, "theta")), tol_m=_length(tol, "tol"),
            tol_rad=angle(tol_theta, "tol_theta"), dwell_s=_duration(dwell, "dwell"), timeout_s=_duration(timeout, "timeout"),
            hold_s=_duration(hold, "hold"), max_amp_v=max_amp, freq_hz=freq, step_map_file=step_map_file,
            device_file=self._device_file, profile=planar_profile(self._device_file),
            out=os.fspath(out) if out is not None else os.path.join("runs", f"{timestamp()}-goto.csv"))
        if given is not None:
            req = dataclasses.replace(req, step_map=given)
        with Progress(progress, "moving") as prog:
            try:
                res = planar_goto_on_bench(self._inner, req, progress=prog.ticks())
            except (MoveFailed, BenchFault) as exc:
                if getattr(exc, "results", None):
                    exc.result = PlanarGotoResult(exc.results[0].as_json(), exc.results[0])
                raise
        if res.final_error_xy_m is not None and res.final_error_rad is not None:
            # the errors are target minus pose
            self.last_pose = (res.target[0] - res.final_error_xy_m[0], res.target[1] - res.final_error_xy_m[1],
                              res.target[2] - res.final_error_rad)
        return PlanarGotoResult(res.as_json(), res)

    def calibrate_planar_steps(self, *, freq: float = 500.0, out: str | os.PathLike | None = None) -> CalibrationResult:
        """Measure the planar step table (one cycle and single steps at several amplitudes of each
        of the six pairs and two rotations) on this planar bench: ``idmbench calibrate steps
        --stage planar``; ``raw`` is the PlanarStepMap to pass to :meth:`goto_planar` (``map=``)."""
        from idmbench.experiment.bench import check_writable, planar_profile
        from idmbench.experiment.options import timestamp
        from idmbench.experiment.planar_goto import PlanarCalibrationPlan, calibrate_planar_on_bench

        self._check_open()
        path = Path(out) if out is not None else Path("runs") / f"{timestamp()}-planar-steps.csv"
        check_writable(path)
        plan = PlanarCalibrationPlan(freq)
        try:
            plan.table()
        except ValueError as exc:
            raise ConfigError(f"freq: {exc}") from None
        m = calibrate_planar_on_bench(self._inner, plan, planar_profile(self._device_file).planar_laser)
        m.write(path)
        return CalibrationResult({"out": str(path), "stage": "planar", "freq_hz": m.freq_hz, "amplitudes": len(m.amp_v),
                                  "source": m.meta.get("source", "")}, m)

    def calibrate_steps(self, *, freq: float = 500.0, out: str | os.PathLike | None = None,
                        record: str | os.PathLike | None = None) -> CalibrationResult:
        """Measure the step-size map (single-step size vs amplitude, forward and backward, at ``freq``
        Hz) on this bench: ``idmbench calibrate steps``. ``out``: the map CSV (default
        ``runs/<time>-stepmap.csv``); ``record``: also keep the calibration run's recording.
        Pass the result to :meth:`goto` (``map=``) to move without measuring it again."""
        from idmbench.experiment.bench import check_writable
        from idmbench.experiment.goto import CalibrationPlan, calibrate_on_bench
        from idmbench.experiment.options import timestamp

        self._check_open()
        path = Path(out) if out is not None else Path("runs") / f"{timestamp()}-stepmap.csv"
        check_writable(path)
        plan = CalibrationPlan(freq)
        try:
            plan.table()
        except ValueError as exc:
            raise ConfigError(f"freq: {exc}") from None
        m = calibrate_on_bench(self._inner, plan, Path(record) if record is not None else None)
        return CalibrationResult(calibration_json(m, m.write(path)), m)

    # ------------------------------------------------------------------------------ procedures
    def balance(self, direction: float | str, *, amp: float = 100.0, freq: float = 300.0, duty: float = 0.95,
                cycles: int = 16, verify_cycles: int = 100, out: str | os.PathLike | None = None,
                progress=None) -> BalanceResult:
        """Channel voltages for pure planar motion along ``direction`` (deg CCW from +x, or ``+x``,
        ``-y`` ...), verified by a run: ``idmbench balance`` on this bench (a planar stage)."""
        from idmbench.api.analysis import _balance

        self._check_open()
        return _balance(direction, amp, freq, duty, cycles, verify_cycles, self._device_file, out, bench=self,
                        progress=progress)

    def identify(self, *, model: str | os.PathLike | None = None, out: str | os.PathLike | None = None,
                 save_dir: str | os.PathLike | None = None, progress=None) -> IdentifyResult:
        """Run the identification experiments here (recordings to ``save_dir``, default
        ``runs/<time>-identify``), then identify k, c, d, mu from them: ``idmbench identify`` without
        recordings."""
        from idmbench.api.analysis import _identify
        from idmbench.ident.experiments import PLAN, default_save_dir, run_plan

        self._check_open()
        from idmbench.ident import load_model

        load_model(os.fspath(model) if model is not None else None)  # validated before anything runs
        folder = Path(save_dir) if save_dir is not None else default_save_dir()
        with Progress(progress, "identification experiments") as prog:
            paths = run_plan(self._inner, folder, PLAN, prog.steps())
        return _identify([str(p) for p in paths], model, out, saved=folder)


def calibration_json(m, out: Path) -> dict:
    """``idmbench calibrate steps --json`` of a step map written to ``out``."""
    return {"out": str(out), "freq_hz": m.freq_hz, "points": len(m.amp_v), "largest_forward_m": max(m.forward_m),
            "largest_backward_m": min(m.backward_m), "source": m.meta.get("source", ""),
            "shaper_half_ticks": m.shaper_half_ticks,
            "ringing_hz": float(m.meta["ringing_hz"]) if "ringing_hz" in m.meta else None}


def goto_json(results: list) -> dict:
    """``idmbench goto --json``: one move's object, or ``moves``, ``settled``, ``max_abs_final_error_m``."""
    if len(results) == 1:
        return results[0].as_json()
    return {"moves": [r.as_json() for r in results],
            "settled": sum(r.status in ("settled", "holding") for r in results),
            "max_abs_final_error_m": max((abs(r.final_error_m) for r in results if r.final_error_m is not None),
                                         default=None)}


def _step_map_option(map, freq: float | None):
    """``map=`` of goto / goto_planar: (the map object or None, its CSV path or None, the step frequency).

    ``map`` is a calibration result, a map object (StepMap, PlanarStepMap), a CSV path, or None (the
    move measures one); a given map fixes the step frequency, and ``freq`` must then agree."""
    step_map = getattr(map, "raw", map)
    if step_map is None or isinstance(step_map, (str, os.PathLike)):
        return None, None if step_map is None else os.fspath(step_map), freq
    if freq is not None and abs(freq - step_map.freq_hz) > 1e-9:
        raise ConfigError(f"freq {freq:g} Hz: the step map was measured at {step_map.freq_hz:g} Hz")
    return step_map, None, step_map.freq_hz


def _length(v: float | str, what: str) -> float:
    if isinstance(v, str):
        from idmbench.units import parse_length

        return parse_length(v, what)
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise UnknownOption(f"{what}: expected a length in m or a string with a unit ('12.5um'), got {v!r}")
    return float(v)


def _duration(v: float | str, what: str) -> float:
    if isinstance(v, str):
        from idmbench.units import parse_duration

        return parse_duration(v, what)
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise UnknownOption(f"{what}: expected a time in s or a string with a unit ('50ms'), got {v!r}")
    return float(v)

