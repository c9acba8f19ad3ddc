"""Frames of the emulated camera, kept beside the link in a folder the host reads after the run.

The camera of the bench is not on the DSP's serial link: it is a device of its own, triggered by
the DSP's tick counter (``ConfigureCamera``), whose frames reach the host beside the link. The
emulator's camera writes each frame as it is exposed into the folder given to
``firmware-sim --camera-dir``: ``frame_NNNNNN.npy`` (the image, uint16) and one JSON line per
frame in ``frames.jsonl`` (its metadata, ``CameraFrame.metadata()``), flushed at once, so a run
that faults or is interrupted keeps every frame taken (docs/camera.md, "Frames beside the link").

Like a real camera, it never holds up the DSP: exposures are rendered and written by a worker
process while the interrupt loop goes on answering the host (a 1024 x 1024 frame takes a few
tenths of a second to render, longer than the host waits for an answer).
"""

from __future__ import annotations

import json
import multiprocessing
import os
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

INDEX = "frames.jsonl"


def save_frame(folder: Path, frame) -> None:
    name = f"frame_{frame.frame_id:06d}.npy"
    np.save(folder / name, frame.image)
    with open(folder / INDEX, "a", encoding="utf-8") as fh:
        fh.write(json.dumps({**frame.metadata(), "file": name}) + "\n")
        fh.flush()


def _render_and_save(folder: Path, config, fs_hz: float, exposure_ticks: int, exposure) -> None:
    from idmbench.model.camera import render_exposure

    save_frame(folder, render_exposure(config, fs_hz, exposure_ticks, exposure))


class FrameStore:
    """Renders exposures and writes their frames into ``folder`` (created if needed), in a worker."""

    def __init__(self, folder: str | os.PathLike):
        self.folder = Path(folder)
        self.folder.mkdir(parents=True, exist_ok=True)
        # fork: the worker inherits the compiled kernels; one worker keeps the frames in order
        self._pool = ProcessPoolExecutor(max_workers=1, mp_context=multiprocessing.get_context("fork"))
        self._pending: list = []

    def clear(self) -> None:
        """A new run: wait for the last run's frames, then empty the folder."""
        self.drain()
        for p in self.folder.glob("frame_*.npy"):
            p.unlink()
        (self.folder / INDEX).unlink(missing_ok=True)

    def submit(self, collector, exposure) -> None:
        """Render and save one completed exposure of ``collector`` (a FrameCollector) in the worker."""
        self._pending = [f for f in self._pending if not f.done()]
        self._pending.append(self._pool.submit(_render_and_save, self.folder, collector.config, collector.fs_hz,
                                               collector.exposure_ticks, exposure))

    def drain(self) -> None:
        for f in self._pending:
            f.result()
        self._pending = []
