"""Closed-loop positioning: the controller a DSP runs in its 20 kHz interrupt (pure code).

* :mod:`~idmbench.control.steps`: what one step is on the DA (forward, backward, coarse cycle).
* :mod:`~idmbench.control.stepmap`: the step-size map (step size against amplitude, both ways),
  its CSV file, and the per-DA-code tables the controller inverts.
* :mod:`~idmbench.control.controller`: :class:`MoveController`, the per-tick state machine
  (moving, in window, settled, holding, failed) with the exact chunked form of its tick loop.
* :mod:`~idmbench.control.loop`: runs a controller against a bench model (``counts = step(codes)``),
  chunked between decision points; the emulator and the host model both use it.
* the planar stage: :mod:`~idmbench.control.planar_steps` (the eight step kinds on three DA
  channels), :mod:`~idmbench.control.planar_stepmap` (the planar step table and its file),
  :mod:`~idmbench.control.planar_calibrate` (its calibration run), :mod:`~idmbench.control.planar`
  (the NNLS step choice), :mod:`~idmbench.control.planar_controller` (the planar move, a
  :class:`~idmbench.control.controller.SegmentedMove` like the 1-D one).

Only numpy, the standard library, :mod:`idmbench.model` and :mod:`idmbench.protocol` are imported
here, so the emulator (``firmware_sim``) can run the same code (docs/closed-loop.md).
"""

from idmbench.control.controller import FailReason, MoveConfig, MoveController, MoveState
from idmbench.control.stepmap import StepMap, StepTables

__all__ = ["FailReason", "MoveConfig", "MoveController", "MoveState", "StepMap", "StepTables"]
