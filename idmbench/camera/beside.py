"""Frames that the bench's camera left beside the link, turned into one TIFF stack for the run.

The camera is triggered by the DSP's tick counter (``ConfigureCamera``) but is not on the link:
its frames arrive in a folder (``firmware-sim --camera-dir``: ``frame_NNNNNN.npy`` plus one JSON
line of metadata per frame in ``frames.jsonl``; docs/camera.md, "Frames beside the link"). After a
run, complete or not, :func:`stack_frames` writes them as one ImageJ TIFF with per-frame metadata.
"""

from __future__ import annotations

import json
import os
import time
from pathlib import Path
from typing import Any

import numpy as np

from idmbench.errors import CameraError

INDEX = "frames.jsonl"


def frame_index(folder: str | os.PathLike) -> list[dict[str, Any]]:
    """The metadata of every frame in the folder, in frame order ([] when there are none)."""
    path = Path(folder) / INDEX
    if not path.exists():
        return []
    rows = []
    for lineno, line in enumerate(path.read_text(encoding="utf-8").splitlines(), 1):
        if line.strip():
            try:
                rows.append(json.loads(line))
            except json.JSONDecodeError:
                raise CameraError(f"{path}: line {lineno} is not JSON") from None
    return sorted(rows, key=lambda r: r["frame_id"])


def expected_frames(n_ticks: int, every_ticks: int, exposure_ticks: int) -> int:
    """Frames a run of ``n_ticks`` ticks exposes completely (a trigger every ``every_ticks`` from tick 0)."""
    return 0 if n_ticks < exposure_ticks else (n_ticks - exposure_ticks) // every_ticks + 1


def wait_for_frames(folder: str | os.PathLike, count: int, timeout_s: float) -> int:
    """Wait until ``count`` frames are in the folder (the camera renders after the exposure), or the timeout."""
    deadline = time.monotonic() + timeout_s
    while True:
        have = len(frame_index(folder))
        if have >= count or time.monotonic() >= deadline:
            return have
        time.sleep(0.05)


def stack_frames(folder: str | os.PathLike, out: str | os.PathLike, run_meta: dict[str, Any]) -> tuple[Path | None, int]:
    """Write the folder's frames into the TIFF stack ``out``; (path or None if no frame, count)."""
    from idmbench.camera.tiff import write_stack

    rows = frame_index(folder)
    if not rows:
        return None, 0
    images = [np.load(Path(folder) / r["file"]) for r in rows]
    meta = [{k: v for k, v in r.items() if k != "file"} for r in rows]
    first = meta[0]
    run = {"pixel_size_m": first["pixel_size_m"], "bit_depth": first["bit_depth"], "gain_dn_per_e": first["gain_dn_per_e"],
           **run_meta}
    return write_stack(out, images, meta, run), len(images)
