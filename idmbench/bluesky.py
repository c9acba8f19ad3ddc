"""Bluesky devices for the stage (ophyd-async): ``pip install 'idmbench[bluesky]'``.

Imported only on demand (``import idmbench`` does not load ophyd-async or bluesky)::

    import bluesky.plans as bp
    from bluesky import RunEngine
    import idmbench
    from idmbench.bluesky import Laser, Slider

    RE = RunEngine()
    with idmbench.Bench.open() as bench:             # the emulator, or Bench.open("/dev/ttyUSB0")
        slider, laser = Slider(bench, name="slider"), Laser(bench, name="laser")
        RE(bp.scan([laser], slider, 0.0, 20e-6, 11))  # 11 closed-loop targets, 0 .. 20 um

* :class:`Slider`: the 1-D slider as a Bluesky movable. ``set(target_m)`` is a closed-loop move
  (:meth:`idmbench.Bench.goto`: the device's controller on the laser); its status is done when
  the move has settled (inside the window ``tolerance`` for ``dwell``) and fails with the
  move's error (MoveFailed, BenchFault ...) otherwise. ``readback`` (m) is the laser's reading at
  the end of the move: the mean of the laser words over the controller's averaging window.
  The step-size map is measured once, on the first move (``idmbench calibrate steps``), unless
  one is given; each move's recording is kept in ``out_dir`` (default ``runs/<time>-bluesky``).
* :class:`Laser`: the laser interferometer as a Bluesky readable/triggerable; ``position`` (m) is
  the laser's reading at the end of the latest move on the bench (NaN before one).

* :class:`PlanarStage`: the planar stage, its children ``x``, ``y`` (m) and ``theta`` (rad) each a
  movable: setting one is a closed-loop move of the plate (:meth:`idmbench.Bench.goto_planar`)
  to that value with the other two held at their setpoints (initially where the plate is);
  ``readback`` of each is the laser's pose at the end of the move. The planar step table is
  measured once, on the first move. :class:`PlanarLaser` reads the latest pose (x, y, theta).

All bench calls run in one worker thread, one at a time, off the RunEngine's event loop.
"""

from __future__ import annotations

import asyncio
import math
import os
import threading
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

from ophyd_async.core import AsyncStatus, StandardReadable, soft_signal_r_and_setter
from ophyd_async.core import StandardReadableFormat as Format

from idmbench.errors import ConfigError

__all__ = ["Slider", "Laser", "PlanarStage", "PlanarLaser", "BenchWorker"]


class BenchWorker:
    """One bench shared by the devices: a single worker thread, the step map, the recordings' folder."""

    def __init__(self, bench, out_dir: str | os.PathLike | None = None, step_map=None, freq_hz: float = 500.0):
        from idmbench.experiment.options import timestamp

        self.bench = bench
        self.out_dir = Path(out_dir) if out_dir is not None else Path("runs") / f"{timestamp()}-bluesky"
        self.step_map = step_map
        self.freq_hz = float(freq_hz)
        self.moves = 0
        self._pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix="idmbench-bench")
        self._lock = threading.Lock()

    @classmethod
    def of(cls, bench, **options) -> "BenchWorker":
        """The worker of ``bench`` (made on first use, then shared by every device of that bench)."""
        worker = getattr(bench, "_bluesky_worker", None)
        if worker is None:
            worker = cls(bench, **options)
            bench._bluesky_worker = worker
        return worker

    async def call(self, fn, *args, **kw):
        """Run ``fn(*args, **kw)`` in the worker thread; await its result (its exception)."""
        def locked():
            with self._lock:
                return fn(*args, **kw)

        return await asyncio.get_running_loop().run_in_executor(self._pool, locked)

    def move(self, target_m: float, **goto_options):
        """One closed-loop move (blocking): the step map first if there is none yet."""
        if self.bench.stage != "linear":
            raise ConfigError(f"idmbench.bluesky: Slider and Laser need the linear bench (this is the {self.bench.stage} "
                              f"stage: use PlanarStage and PlanarLaser)")
        if self.step_map is None:
            self.out_dir.mkdir(parents=True, exist_ok=True)
            self.step_map = self.bench.calibrate_steps(freq=self.freq_hz, out=self.out_dir / "stepmap.csv")
        self.moves += 1
        return self.bench.goto(target_m, map=self.step_map, out=self.out_dir / f"move-{self.moves:03d}.csv",
                               progress=False, **goto_options)


    def move_planar(self, target: tuple[float, float, float], **goto_options):
        """One closed-loop move of the planar stage (blocking): the step table first if there is none yet."""
        if self.bench.stage != "planar":
            raise ConfigError("idmbench.bluesky: PlanarStage and PlanarLaser need the planar stage")
        if self.step_map is None:
            self.out_dir.mkdir(parents=True, exist_ok=True)
            self.step_map = self.bench.calibrate_planar_steps(freq=self.freq_hz, out=self.out_dir / "planar-steps.csv")
        self.moves += 1
        return self.bench.goto_planar(*target, map=self.step_map, out=self.out_dir / f"move-{self.moves:03d}.csv",
                                      progress=False, **goto_options)


class Slider(StandardReadable):
    """The 1-D slider: ``set(target_m)`` moves there in closed loop; ``readback`` is the laser (m).

    bench : an open :class:`idmbench.Bench` (linear)
    tolerance : the window half-width, m (>= one laser count); dwell : s inside it before the
        move counts as settled; timeout : s before the move fails; max_amp : largest step, V
    step_map : a step map (``bench.calibrate_steps()``, a StepMap or a CSV path); None: measured
        on the first move; out_dir : where the moves' recordings go
    """

    def __init__(self, bench, name: str = "", *, tolerance: float = 5e-9, dwell: float = 0.05, timeout: float = 5.0,
                 max_amp: float = 100.0, step_map=None, out_dir: str | os.PathLike | None = None):
        self._worker = BenchWorker.of(bench, out_dir=out_dir, step_map=step_map)
        self._goto = {"tol": float(tolerance), "dwell": float(dwell), "timeout": float(timeout), "max_amp": float(max_amp)}
        with self.add_children_as_readables(Format.HINTED_SIGNAL):
            self.readback, self._set_readback = soft_signal_r_and_setter(float, math.nan, units="m", precision=9)
        with self.add_children_as_readables(Format.CONFIG_SIGNAL):
            self.tolerance, _set_tol = soft_signal_r_and_setter(float, float(tolerance), units="m", precision=9)
            self.dwell, _set_dwell = soft_signal_r_and_setter(float, float(dwell), units="s")
        self.setpoint, self._set_setpoint = soft_signal_r_and_setter(float, math.nan, units="m", precision=9)
        self.last_move = None
        """The latest move's :class:`idmbench.api.results.GotoResult` (its recording: ``.out``)."""
        super().__init__(name=name)
        if bench.last_position_m is not None:
            self._set_readback(bench.last_position_m)

    @AsyncStatus.wrap
    async def set(self, value: float) -> None:
        """Move to ``value`` (m) in closed loop; done when settled, failed with the move's error."""
        target = float(value)
        self._set_setpoint(target)
        try:
            result = await self._worker.call(self._worker.move, target, **self._goto)
        except Exception as exc:  # MoveFailed / BenchFault carry what was recorded
            moved = getattr(exc, "result", None)
            if moved is not None and moved.moves[-1].final_error_m is not None:
                self._set_readback(moved.moves[-1].target_m + moved.moves[-1].final_error_m)
            raise
        self.last_move = result
        self._set_readback(target + result.final_error_m)

    async def stop(self, success: bool = True) -> None:
        """A move ends by itself (settled, or failed at its timeout); nothing to stop from here."""


class Laser(StandardReadable):
    """The laser interferometer: ``position`` (m), the reading at the end of the latest move."""

    def __init__(self, bench, name: str = ""):
        self._bench = bench
        with self.add_children_as_readables(Format.HINTED_SIGNAL):
            self.position, self._set_position = soft_signal_r_and_setter(float, math.nan, units="m", precision=9)
        super().__init__(name=name)

    @AsyncStatus.wrap
    async def trigger(self) -> None:
        """Take the bench's latest laser reading (that of the latest closed-loop move)."""
        p = self._bench.last_position_m
        self._set_position(math.nan if p is None else float(p))


class PlanarAxis(StandardReadable):
    """One axis of :class:`PlanarStage` (``x``, ``y`` in m, ``theta`` in rad): ``set`` moves the plate
    there in closed loop, the other axes held at their setpoints; ``readback`` is the laser's."""

    def __init__(self, move, index: int, units: str, name: str = ""):
        # the stage's move coroutine, not the stage: a Device attribute would become a child
        self._move, self._index = move, index
        with self.add_children_as_readables(Format.HINTED_SIGNAL):
            self.readback, self._set_readback = soft_signal_r_and_setter(float, 0.0, units=units, precision=9)
        self.setpoint, self._set_setpoint = soft_signal_r_and_setter(float, 0.0, units=units, precision=9)
        super().__init__(name=name)

    @AsyncStatus.wrap
    async def set(self, value: float) -> None:
        """Move this axis to ``value`` (m or rad); done when the plate has settled, failed otherwise."""
        await self._move(self._index, float(value))

    async def stop(self, success: bool = True) -> None:
        """A move ends by itself (settled, or failed at its timeout); nothing to stop from here."""


class PlanarStage(StandardReadable):
    """The planar stage as three movables ``x``, ``y`` (m) and ``theta`` (rad), in closed loop on the
    three-axis laser.

    bench : an open :class:`idmbench.Bench` of the planar stage
    tolerance : the window radius in x, y, m; tolerance_theta : its half-width in theta, rad;
    dwell, timeout : s; step_map : a planar step table (``bench.calibrate_planar_steps()``), else
    measured on the first move; out_dir : where the moves' recordings go
    """

    def __init__(self, bench, name: str = "", *, tolerance: float = 10e-9, tolerance_theta: float = 2e-6,
                 dwell: float = 0.05, timeout: float = 5.0, step_map=None, out_dir: str | os.PathLike | None = None):
        self._worker = BenchWorker.of(bench, out_dir=out_dir, step_map=step_map)
        self._goto = {"tol": float(tolerance), "tol_theta": float(tolerance_theta), "dwell": float(dwell),
                      "timeout": float(timeout)}
        self._target = list(bench.last_pose or (0.0, 0.0, 0.0))
        self.last_move = None
        """The latest move's :class:`idmbench.api.results.PlanarGotoResult`."""
        with self.add_children_as_readables():
            self.x = PlanarAxis(self.move_axis, 0, "m")
            self.y = PlanarAxis(self.move_axis, 1, "m")
            self.theta = PlanarAxis(self.move_axis, 2, "rad")
        super().__init__(name=name)

    async def move_axis(self, index: int, value: float) -> None:
        target = list(self._target)
        target[index] = value
        for axis, v in zip((self.x, self.y, self.theta), target):
            axis._set_setpoint(v)
        bench = self._worker.bench
        try:
            result = await self._worker.call(self._worker.move_planar, tuple(target), **self._goto)
        finally:
            if bench.last_pose is not None:
                for axis, v in zip((self.x, self.y, self.theta), bench.last_pose):
                    axis._set_readback(v)
        self._target = target
        self.last_move = result


class PlanarLaser(StandardReadable):
    """The three-axis laser of the planar stage: ``x``, ``y`` (m), ``theta`` (rad), the pose at the end
    of the latest closed-loop move."""

    def __init__(self, bench, name: str = ""):
        self._bench = bench
        with self.add_children_as_readables(Format.HINTED_SIGNAL):
            self.x, self._set_x = soft_signal_r_and_setter(float, math.nan, units="m", precision=9)
            self.y, self._set_y = soft_signal_r_and_setter(float, math.nan, units="m", precision=9)
            self.theta, self._set_theta = soft_signal_r_and_setter(float, math.nan, units="rad", precision=9)
        super().__init__(name=name)

    @AsyncStatus.wrap
    async def trigger(self) -> None:
        """Take the bench's latest pose (that of the latest closed-loop move)."""
        pose = self._bench.last_pose or (math.nan,) * 3
        for setter, v in zip((self._set_x, self._set_y, self._set_theta), pose):
            setter(float(v))
