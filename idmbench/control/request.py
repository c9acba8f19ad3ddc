"""A ConfigureMove (ConfigurePlanarMove) request and a step map (planar step table) -> the controller's
MoveConfig (PlanarMoveConfig), on the device and in the host model alike."""

from __future__ import annotations

import math

from idmbench.control.controller import MoveConfig
from idmbench.control.stepmap import StepMap
from idmbench.control.steps import period_ticks
from idmbench.model.constants import FS_HZ, V_MAX
from idmbench.protocol.messages import ConfigureMove, ConfigurePlanarMove


def max_code(max_amp_v: float) -> int:
    """Largest DA code whose voltage does not exceed ``max_amp_v``."""
    return int(math.floor(max_amp_v / V_MAX * 255 + 1e-9))


def move_config(msg: ConfigureMove, step_map: StepMap, fs_hz: float = FS_HZ) -> MoveConfig:
    """The move ``msg`` asks for, with the step shapes of ``step_map``; ValueError if it cannot run."""
    if not math.isclose(msg.freq_hz, step_map.freq_hz, rel_tol=1e-9):
        raise ValueError(f"freq_hz {msg.freq_hz:g}: the step map was measured at {step_map.freq_hz:g} Hz")
    cfg = MoveConfig(target_counts=msg.target_counts, tol_counts=msg.tol_counts, dwell_ticks=msg.dwell_ticks,
                     timeout_ticks=msg.timeout_ticks, hold_ticks=msg.hold_ticks, max_code=max_code(msg.max_amp_v),
                     period_ticks=period_ticks(step_map.freq_hz, fs_hz), settle_ticks=step_map.settle_ticks,
                     average_ticks=step_map.average_ticks, shaper_half_ticks=step_map.shaper_half_ticks)
    return cfg.validate()


def planar_move_config(msg: ConfigurePlanarMove, step_map, optics_n: int, geometry, fs_hz: float = FS_HZ):
    """The planar move ``msg`` asks for, with the step shapes of ``step_map`` (a PlanarStepMap) and the
    device's laser (``optics_n``, ``geometry``); ValueError if it cannot run."""
    from idmbench.control.planar_controller import PlanarMoveConfig

    if not math.isclose(msg.freq_hz, step_map.freq_hz, rel_tol=1e-9):
        raise ValueError(f"freq_hz {msg.freq_hz:g}: the step table was measured at {step_map.freq_hz:g} Hz")
    cfg = PlanarMoveConfig(target=(msg.target_x_m, msg.target_y_m, msg.target_theta_rad), tol_m=msg.tol_m,
                           tol_rad=msg.tol_rad, dwell_ticks=msg.dwell_ticks, timeout_ticks=msg.timeout_ticks,
                           hold_ticks=msg.hold_ticks, max_code=max_code(msg.max_amp_v),
                           period_ticks=period_ticks(step_map.freq_hz, fs_hz), settle_ticks=step_map.settle_ticks,
                           average_ticks=step_map.average_ticks, optics_n=optics_n, geometry=geometry)
    return cfg.validate()
