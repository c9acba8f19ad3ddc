"""Frame stacks on disk: one multi-page TIFF with per-frame metadata, and readers for TIFF/PNG.

The stack is an ImageJ hyperstack (axes TYX, uint16 or uint8) that Fiji/ImageJ and napari open as
a time series, calibrated in um (``XResolution``/``YResolution`` in pixels per um, ImageJ
``unit: um``). Metadata:

* run level, in the ImageJ ``Info`` property (JSON): ``pixel_size_m``, ``gain_dn_per_e``,
  ``bit_depth``, ``fs_hz``, ``cycles`` and whatever else the writer was given;
* per frame, in the ImageJ slice label (JSON, shown by Fiji for each slice): ``frame_id``, ``tick``,
  ``t_s``, ``exposure_s``, and the same optics keys.

Writing streams: frames go into ``NAME.partial`` (a plain multi-page TIFF with a JSON
ImageDescription per page, readable by this module and by any TIFF reader), and ``close()``
rewrites it as the ImageJ stack ``NAME`` and removes the partial file. A run that dies keeps its
frames in the partial file.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from idmbench.errors import CameraError

FRAME_KEYS = ("frame_id", "tick", "t_s", "exposure_s", "exposure_ticks")
RUN_KEYS = ("pixel_size_m", "gain_dn_per_e", "bit_depth")
IMAGE_SUFFIXES = (".tif", ".tiff", ".png")


@dataclass
class FrameStack:
    """Frames read from disk: ``images`` (2-D arrays; memory-mapped for our stacks), metadata."""

    images: list[np.ndarray]
    frame_meta: list[dict[str, Any]]
    run_meta: dict[str, Any] = field(default_factory=dict)
    source: str = ""
    names: list[str] = field(default_factory=list)

    @property
    def pixel_size_m(self) -> float | None:
        v = self.run_meta.get("pixel_size_m")
        if v is None and self.frame_meta:
            v = self.frame_meta[0].get("pixel_size_m")
        return float(v) if v is not None else None

    def __len__(self) -> int:
        return len(self.images)


def _jsonable(d: dict[str, Any]) -> dict[str, Any]:
    out = {}
    for k, v in d.items():
        if isinstance(v, np.generic):
            v = v.item()
        out[k] = v
    return out


class FrameStackWriter:
    """``with FrameStackWriter(path, pixel_size_m=10e-6, bit_depth=12, gain_dn_per_e=0.2) as w: w.write(img, frame_id=0, tick=0, exposure_s=0.01)``."""

    def __init__(self, path: str | os.PathLike, **run_meta: Any):
        import tifffile

        self.path = Path(path)
        if self.path.suffix.lower() not in (".tif", ".tiff"):
            raise CameraError(f"{self.path}: a frame stack must be a .tif or .tiff file")
        if run_meta.get("pixel_size_m") is None or not run_meta["pixel_size_m"] > 0:
            raise CameraError("a frame stack needs pixel_size_m > 0")
        self.run_meta = _jsonable(run_meta)
        self.partial = self.path.with_name(self.path.name + ".partial")
        try:
            self._tif = tifffile.TiffWriter(self.partial, bigtiff=True)
        except OSError as exc:
            raise CameraError(f"cannot write {self.partial}: {exc.strerror or exc}") from None
        self._shape: tuple[int, int] | None = None
        self._dtype = None
        self.count = 0

    def write(self, image: np.ndarray, **frame_meta: Any) -> None:
        img = np.asarray(image)
        if img.ndim != 2 or img.dtype not in (np.uint8, np.uint16):
            raise CameraError(f"frames must be 2-D uint8/uint16 images, got {img.dtype} {img.shape}")
        if self._shape is None:
            self._shape, self._dtype = img.shape, img.dtype
        elif img.shape != self._shape or img.dtype != self._dtype:
            raise CameraError(f"frame {self.count}: {img.dtype} {img.shape} differs from the first frame's "
                              f"{self._dtype} {self._shape}")
        meta = {"frame_id": self.count, **_jsonable(frame_meta)}
        desc = json.dumps({"run": self.run_meta, "frame": meta})
        self._tif.write(img, description=desc, metadata=None, contiguous=False)
        self._tif._fh.flush()
        self.count += 1

    def close(self) -> Path | None:
        """Finish: rewrite the partial file as the ImageJ stack. Returns its path (None if no frames)."""
        if self._tif is None:
            return self.path
        self._tif.close()
        self._tif = None
        if self.count == 0:
            self.partial.unlink(missing_ok=True)
            return None
        stack = read_frames(self.partial)
        write_stack(self.path, stack.images, stack.frame_meta, self.run_meta)
        self.partial.unlink()
        return self.path

    def __enter__(self) -> "FrameStackWriter":
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is None:
            self.close()
        elif self._tif is not None:  # keep what was taken in the partial file
            self._tif.close()
            self._tif = None


def write_stack(path: str | os.PathLike, images, frame_meta: list[dict[str, Any]], run_meta: dict[str, Any]) -> Path:
    """Write frames (a sequence of equal 2-D uint8/uint16 arrays) as one ImageJ hyperstack TIFF."""
    import tifffile

    path = Path(path)
    images = list(images)
    if not images:
        raise CameraError("no frames to write")
    if len(frame_meta) != len(images):
        raise CameraError("one metadata dict per frame is needed")
    px = run_meta.get("pixel_size_m")
    if px is None or not px > 0:
        raise CameraError("a frame stack needs pixel_size_m > 0")
    first = np.asarray(images[0])
    if any(np.asarray(im).shape != first.shape or np.asarray(im).dtype != first.dtype for im in images):
        raise CameraError("all frames of a stack must have the same size and type")
    run = _jsonable(run_meta)
    labels = [json.dumps({**{k: run[k] for k in RUN_KEYS if k in run}, **_jsonable(m)}) for m in frame_meta]
    px_um = float(px) * 1e6
    ij = {"axes": "TYX", "unit": "um", "Info": json.dumps(run), "Labels": labels}
    if len(frame_meta) > 1 and "t_s" in frame_meta[0] and "t_s" in frame_meta[1]:
        ij["finterval"] = float(frame_meta[1]["t_s"]) - float(frame_meta[0]["t_s"])
    tmp = path.with_name(path.name + ".tmp")
    try:
        tifffile.imwrite(tmp, np.stack(images), imagej=True, metadata=ij, resolution=(1.0 / px_um, 1.0 / px_um))
        os.replace(tmp, path)
    except OSError as exc:
        raise CameraError(f"cannot write {path}: {exc.strerror or exc}") from None
    return path


def read_frames(source: str | os.PathLike) -> FrameStack:
    """Frames from a multi-page TIFF (ours or any), or a folder of TIFF/PNG frames sorted by name."""
    p = Path(source)
    if p.is_dir():
        return _read_folder(p)
    if not p.exists():
        raise CameraError(f"{p}: no such file or folder")
    if p.suffix.lower() == ".png":
        img = _read_png(p)
        return FrameStack([img], [{}], {}, str(p), [p.name])
    return _read_tiff(p)


def _read_tiff(p: Path) -> FrameStack:
    import tifffile

    try:
        with tifffile.TiffFile(p) as tif:
            ij = tif.imagej_metadata or {}
            if ij and len(tif.series) == 1:
                try:  # a long run does not fit in memory: map the (uncompressed, contiguous) frames
                    data = tifffile.memmap(p, mode="r")
                except ValueError:
                    data = tif.series[0].asarray()
                images = [data] if data.ndim == 2 else list(data.reshape(-1, *data.shape[-2:]))
                labels = ij.get("Labels") or []
                frame_meta = [_loads(lb) for lb in labels] if len(labels) == len(images) else [{} for _ in images]
                run_meta = _loads(ij.get("Info", ""))
            else:  # plain multi-page TIFF (our partial file, or another camera's)
                images, frame_meta, run_meta = [], [], {}
                for page in tif.pages:
                    images.append(page.asarray())
                    d = _loads(page.description)
                    frame_meta.append(d.get("frame", {}) if "frame" in d else {})
                    run_meta = run_meta or d.get("run", {})
            if not run_meta.get("pixel_size_m"):
                px = _pixel_size_from_tags(tif)
                if px:
                    run_meta["pixel_size_m"] = px
    except (tifffile.TiffFileError, OSError, ValueError) as exc:
        raise CameraError(f"{p}: not a readable TIFF ({exc})") from None
    return FrameStack(images, frame_meta, run_meta, str(p), [f"{p.name}[{i}]" for i in range(len(images))])


def _pixel_size_from_tags(tif) -> float | None:
    """Pixel size (m) from the resolution tags, when the file states a unit (inch/cm or ImageJ um)."""
    page = tif.pages[0]
    tags = page.tags
    if "XResolution" not in tags:
        return None
    num, den = tags["XResolution"].value
    if not num or not den:
        return None
    per_unit = num / den  # pixels per unit
    unit = tags["ResolutionUnit"].value if "ResolutionUnit" in tags else 1
    ij = tif.imagej_metadata or {}
    if ij.get("unit") in ("um", "micron", "\\u00B5m", "µm"):
        return 1e-6 / per_unit
    if int(unit) == 2:  # inch
        return 0.0254 / per_unit if per_unit > 1000 else None  # 72/300 dpi are screen values, not optics
    if int(unit) == 3:  # centimetre
        return 0.01 / per_unit if per_unit > 100 else None
    return None


def _loads(s: Any) -> dict[str, Any]:
    if not s or not isinstance(s, str):
        return {}
    try:
        v = json.loads(s)
    except ValueError:
        return {}
    return v if isinstance(v, dict) else {}


def _read_png(p: Path) -> np.ndarray:
    import imageio.v3 as iio

    try:
        img = iio.imread(p)
    except Exception as exc:  # imageio raises plugin-specific errors for corrupt files
        raise CameraError(f"{p}: not a readable PNG ({exc})") from None
    return np.asarray(img)


def _read_folder(d: Path) -> FrameStack:
    files = sorted(f for f in d.iterdir() if f.is_file() and f.suffix.lower() in IMAGE_SUFFIXES)
    if not files:
        raise CameraError(f"{d}: no .tif/.tiff/.png frames in the folder")
    images: list[np.ndarray] = []
    metas: list[dict[str, Any]] = []
    run_meta: dict[str, Any] = {}
    names = []
    for f in files:
        st = _read_png(f) if f.suffix.lower() == ".png" else _read_tiff(f)
        if isinstance(st, np.ndarray):
            images.append(st)
            metas.append({})
            names.append(f.name)
        else:
            images.extend(st.images)
            metas.extend(st.frame_meta)
            names.extend(f.name if len(st) == 1 else n for n in st.names)
            run_meta = run_meta or st.run_meta
    return FrameStack(images, metas, run_meta, str(d), names)
