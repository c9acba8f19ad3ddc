"""What the 1-D and the planar closed-loop moves share on the host: ``idmbench goto`` and
``idmbench calibrate steps`` (:mod:`idmbench.experiment.goto`, :mod:`idmbench.experiment.planar_goto`).

The defaults of a move; the refusals of its window, times and limits (one line each, before
anything moves); the step map file; the runs on the bench, streamed into a recording that keeps
every sample received whatever ends the run; a move controller run on the host model as the
device runs it; the figures read off a move's laser words.
"""

from __future__ import annotations

import math
from typing import Callable

import numpy as np

from idmbench.control.stepmap import StepMapError
from idmbench.errors import BenchFault, ConfigError, IdmbenchError, Interrupted
from idmbench.model.constants import FS_HZ, count_m
from idmbench.model.sensor import decode_words
from idmbench.recording import RecordingWriter

DEFAULT_FREQ_HZ = 500.0
DEFAULT_DWELL_S = 0.05
DEFAULT_TIMEOUT_S = 5.0
HOLD_AVERAGE_TICKS = 256
"""The hold is judged on 12.8 ms sliding means of the laser words: drift is slow, and the 32-tick
readings of the controller still carry about 0.4 nm of the 2 nm sensor noise."""


class MoveFailed(IdmbenchError):
    """A closed-loop move ended FAILED (timeout, no motion); its recording is kept."""


# ------------------------------------------------------------------------------------ the request


def read_step_map_file(kind, path: str | None, freq_hz: float | None):
    """(the map read from ``path`` with ``kind.read``, or None; the step frequency, Hz).

    A map fixes the frequency, and a ``freq_hz`` given beside it must agree; without a map the
    frequency is ``freq_hz`` or DEFAULT_FREQ_HZ. ConfigError (one line) for a bad file."""
    if not path:
        return None, DEFAULT_FREQ_HZ if freq_hz is None else float(freq_hz)
    try:
        step_map = kind.read(path)
    except StepMapError as exc:
        raise ConfigError(str(exc)) from None
    if freq_hz is not None and not math.isclose(freq_hz, step_map.freq_hz):
        raise ConfigError(f"--freq {freq_hz:g} Hz: the step map {path} was measured at {step_map.freq_hz:g} Hz")
    return step_map, float(step_map.freq_hz)


def check_tol_m(tol_m: float, optics_n: int) -> None:
    """Refuse (ConfigError, one line) a window ``tol_m`` (m) below one laser count at N = ``optics_n``."""
    one = count_m(optics_n)
    if not (math.isfinite(tol_m) and tol_m >= one):
        raise ConfigError(f"--tol {fmt_m(tol_m)} is below one laser count ({fmt_m(one)} at N = {optics_n}); "
                          f"nothing moved")


def check_times_and_limits(req, max_amp_v: float) -> None:
    """Refuse (ConfigError, one line) the times (s), the amplitude (V, up to the device's
    ``max_amp_v``) and the step frequency (Hz) of a move request (1-D or planar) the bench could
    not run: ``req.dwell_s``, ``hold_s``, ``timeout_s``, ``max_amp_v``, ``freq_hz``."""
    from idmbench.control.steps import period_ticks

    for name, v in (("--dwell", req.dwell_s), ("--hold", req.hold_s)):
        if not (math.isfinite(v) and v >= 0):
            raise ConfigError(f"{name} {v:g} s must be >= 0")
    if not (math.isfinite(req.timeout_s) and 0 < req.timeout_s <= 3600):
        raise ConfigError(f"--timeout {req.timeout_s:g} s must be in (0, 3600] s")
    if not (math.isfinite(req.max_amp_v) and 0 < req.max_amp_v <= max_amp_v):
        raise ConfigError(f"--max-amp {req.max_amp_v:g} V outside (0, {max_amp_v:g}] V")
    try:
        period_ticks(req.freq_hz)
    except ValueError as exc:
        raise ConfigError(f"--freq: {exc}") from None


def fmt_m(x: float) -> str:
    a = abs(x)
    if a >= 1e-3:
        return f"{x * 1e3:.4g} mm"
    if a >= 1e-6:
        return f"{x * 1e6:.4g} um"
    return f"{x * 1e9:.4g} nm"


# ------------------------------------------------------------------------------------ runs on the bench


def check_table_capacity(table: np.ndarray, info) -> None:
    """Refuse (ConfigError) a calibration table longer than the device's DA table (HelloReply ``info``)."""
    if len(table) > info.table_capacity:
        raise ConfigError(f"the calibration table ({len(table)} codes) exceeds the device's {info.table_capacity}")


def stream_table_run(client, n_ticks: int, writer: RecordingWriter | None, **stream) -> np.ndarray:
    """Start the configured DA-table run (a calibration, 1-D or planar: ``stream`` goes to
    start_and_stream) and stream its ``n_ticks`` samples into ``writer`` (None: not recorded),
    finalised when complete, abandoned (kept, marked) on any failure; the counts."""
    from idmbench.experiment.runner import start_and_stream

    try:
        outcome = start_and_stream(client, n_ticks, writer, **stream)
    except KeyboardInterrupt:
        if writer:
            writer.abandon("interrupted")
        raise Interrupted("interrupted: drive set to 0 V") from None
    except BaseException as exc:
        if writer:
            writer.abandon(str(exc) or type(exc).__name__)
        raise
    if writer:
        writer.finalize(samples=len(outcome.words))
    counts, _ = decode_words(outcome.words)
    return counts


def stream_move_run(client, n_ticks: int, writer: RecordingWriter | None, progress, fault_results, **stream):
    """Start the configured move (1-D or planar: ``stream`` goes to start_and_stream) and stream up
    to ``n_ticks`` samples into ``writer`` (None: not recorded); the run's outcome, ``writer`` left
    open for the caller to finalise with the move's figures.

    Nothing received is lost: on a BenchFault the recording is abandoned (kept, marked) and the
    fault gets ``.results = fault_results(words, kept_path)`` before it is raised again; Ctrl-C
    becomes Interrupted, any other IdmbenchError the same error, both naming where the samples are."""
    from idmbench.experiment.runner import start_and_stream

    try:
        return start_and_stream(client, n_ticks, writer, progress, **stream)
    except BenchFault as fault:
        kept = writer.abandon(fault.args[0]) if writer else None
        fault.results = fault_results(fault.outcome.words, kept)
        raise
    except KeyboardInterrupt:
        kept = writer.abandon("interrupted") if writer else None
        where = f"; the {writer.rows} samples received are kept in {kept}" if writer else ""
        raise Interrupted(f"interrupted: drive set to 0 V{where}") from None
    except BaseException as exc:
        if writer:
            kept = writer.abandon(str(exc) or type(exc).__name__)
            if isinstance(exc, IdmbenchError):
                raise type(exc)(f"{exc}; the {writer.rows} samples received are kept in {kept}") from None
        raise


# ------------------------------------------------------------------------------------ the host model


def run_move_on_model(ctl, step: Callable[[np.ndarray], np.ndarray], faults, axis: int | None = None):
    """Controller ``ctl`` run to its end on the model ``step`` (codes -> counts) as the device runs
    it, the profile's beam block (``faults``: from ``beam_block_at_s``, on ``axis`` of a planar
    stage) included: (words, codes, the controller's status with the wire's ``settled`` flag)."""
    from idmbench.control.loop import MoveLoop

    block = faults.beam_block_at_s
    block_tick = None if block is None else int(round(block * FS_HZ))
    cfg = ctl.cfg
    words, codes = MoveLoop(ctl, step, block_tick, axis).advance(cfg.timeout_ticks + cfg.hold_ticks + 10**6)
    st = ctl.status()
    st["settled"] = int(st["settled_tick"] >= 0)
    return words, codes, st


# ------------------------------------------------------------------------------------ figures


def sliding_mean(counts: np.ndarray, n: int) -> np.ndarray:
    """Means of every ``n`` consecutive samples (len - n + 1 of them; empty if shorter)."""
    c = np.asarray(counts, dtype=np.float64)
    if len(c) < n:
        return np.zeros(0)
    s = np.concatenate([[0.0], np.cumsum(c)])
    return (s[n:] - s[:-n]) / n


def status_dict(st) -> dict:
    return {"state": st.state, "reason": st.reason, "steps": st.steps, "settled": st.settled,
            "settled_tick": st.settled_tick, "tick": st.tick}
