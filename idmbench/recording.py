"""Recordings: the documented CSV format (docs/recording-format.md).

UTF-8 CSV; optional leading ``# key: value`` metadata lines; a header; one row per tick with at
least the stage's required columns: ``t_s``, ``drive_v``, ``x_m`` for the linear (1-D) bench;
``t_s``, ``drive1_v``, ``drive2_v``, ``drive3_v``, ``x_m``, ``y_m``, ``theta_rad`` for the planar
stage (``# stage: planar``; no ``stage`` line means linear). Extra columns are kept but not
required. Readers accept files written by other tools (any column order, extra columns, CRLF,
blank lines, missing metadata).

Writing is streaming and crash-safe: :class:`RecordingWriter` appends rows to ``NAME.csv.partial``
as they arrive and renames it to ``NAME.csv`` only when the run finished (``finalize``). After a
fault, ``abandon`` keeps the partial file, marked ``# complete: false``, readable by ``read_recording``.
"""

from __future__ import annotations

import io
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterable, Mapping

import numpy as np

from idmbench.errors import RecordingError

STAGES = ("linear", "planar")
LINEAR_COLUMNS = ("t_s", "drive_v", "x_m")
PLANAR_COLUMNS = ("t_s", "drive1_v", "drive2_v", "drive3_v", "x_m", "y_m", "theta_rad")
REQUIRED_COLUMNS = LINEAR_COLUMNS
"""The linear bench's required columns (kept under its historical name)."""
STAGE_COLUMNS = {"linear": LINEAR_COLUMNS, "planar": PLANAR_COLUMNS}
PARTIAL_SUFFIX = ".partial"

COLUMN_FORMATS = {
    "t_s": "%.5f",  # 10 us
    "drive_v": "%.4f", "drive1_v": "%.4f", "drive2_v": "%.4f", "drive3_v": "%.4f",  # 0.1 mV
    "x_m": "%.6e", "y_m": "%.6e",  # 7 significant digits: < 0.01 count
    "theta_rad": "%.8e",  # 9 significant digits: < 0.01 count over a 50 mm baseline up to 1 rad
}
"""printf format of each known float column; other columns: ``%d`` if integer, else ``%.9g``."""


PLANAR_EXTRA_COLUMNS = ("da1_code", "da2_code", "da3_code", "word_x", "word_y1", "word_y2")
"""Raw columns of a planar recording: the three DA codes and the three laser words of each tick."""
LINEAR_EXTRA_COLUMNS = ("da_code", "word")
"""Raw columns of a linear recording: the DA code and the laser word of each tick."""


def raw_columns(words: np.ndarray, codes: np.ndarray) -> dict[str, np.ndarray]:
    """The raw columns idmbench writes for a chunk: linear words/codes (n,), or planar (n, 3)."""
    if words.ndim == 1:
        return {"da_code": codes, "word": words}
    return {"da1_code": codes[:, 0], "da2_code": codes[:, 1], "da3_code": codes[:, 2],
            "word_x": words[:, 0], "word_y1": words[:, 1], "word_y2": words[:, 2]}


def stage_of(meta: Mapping[str, str]) -> str:
    """The stage a recording's metadata declares (``linear`` when absent); raises on an unknown one."""
    stage = str(meta.get("stage", "linear")).strip().lower() or "linear"
    if stage not in STAGES:
        raise RecordingError(f"stage {stage!r} unknown (expected {' or '.join(STAGES)})")
    return stage


@dataclass
class Recording:
    """One recording: metadata and per-tick columns (SI units).

    ``t_s`` (s), ``drive_v`` (commanded piezo voltage held over [t_i, t_i+1), V) and ``x_m``
    (measured position at t_i, m) are always present; ``extra`` holds other columns by name.
    """

    meta: dict[str, str]
    t_s: np.ndarray
    drive_v: np.ndarray
    x_m: np.ndarray
    extra: dict[str, np.ndarray] = field(default_factory=dict)
    name: str = ""

    def __len__(self) -> int:
        return len(self.t_s)

    stage = "linear"

    @property
    def setup(self) -> str:
        return self.meta.get("setup", "idm").strip().lower()

    @property
    def fs_hz(self) -> float:
        if "fs_hz" in self.meta:
            return float(self.meta["fs_hz"])
        if len(self.t_s) > 1:
            return float(round(1.0 / np.median(np.diff(self.t_s)), 6))
        raise RecordingError(f"{self.name or 'recording'}: no fs_hz and too short to infer it")

    def meta_float(self, key: str, default: float | None = None) -> float | None:
        try:
            return float(self.meta[key])
        except (KeyError, ValueError):
            return default


@dataclass
class PlanarRecording:
    """A recording of the planar (x, y, theta) stage: metadata and per-tick columns (SI units).

    ``drive_v`` is (n, 3): the commanded piezo voltage of actuators 1..3 held over [t_i, t_i+1), V;
    ``pose`` is (n, 3): x_m, y_m (m) and theta_rad (rad, counter-clockwise) of the plate decoded
    from the three laser words sampled at t_i. ``extra`` holds other columns by name.
    """

    meta: dict[str, str]
    t_s: np.ndarray
    drive_v: np.ndarray
    pose: np.ndarray
    extra: dict[str, np.ndarray] = field(default_factory=dict)
    name: str = ""

    stage = "planar"
    fs_hz = Recording.fs_hz
    meta_float = Recording.meta_float

    def __len__(self) -> int:
        return len(self.t_s)

    @property
    def x_m(self) -> np.ndarray:
        return self.pose[:, 0]

    @property
    def y_m(self) -> np.ndarray:
        return self.pose[:, 1]

    @property
    def theta_rad(self) -> np.ndarray:
        return self.pose[:, 2]

    def columns(self) -> dict[str, np.ndarray]:
        """The required planar columns (after ``t_s``) by name."""
        d, p = self.drive_v, self.pose
        return {"drive1_v": d[:, 0], "drive2_v": d[:, 1], "drive3_v": d[:, 2], "x_m": p[:, 0], "y_m": p[:, 1],
                "theta_rad": p[:, 2]}


def _format_meta(meta: Mapping[str, object]) -> str:
    lines = []
    for k, v in meta.items():
        text = str(v).replace("\n", " ")
        lines.append(f"# {k}: {text}\n")
    return "".join(lines)


def _column_format(name: str, col: np.ndarray) -> str:
    fmt = COLUMN_FORMATS.get(name)
    if fmt is not None:
        return fmt
    return "%d" if np.issubdtype(col.dtype, np.integer) else "%.9g"


def _format_rows(columns: Mapping[str, np.ndarray]) -> str:
    """CSV rows of named columns, each in its :data:`COLUMN_FORMATS` format."""
    cols = [np.asarray(v) for v in columns.values()]
    if not cols or len(cols[0]) == 0:
        return ""
    fmts = [_column_format(name, c) for name, c in zip(columns, cols)]
    # an object array keeps integer columns exact while the float columns keep their precision
    table = np.empty((len(cols[0]), len(cols)), dtype=object)
    for j, c in enumerate(cols):
        table[:, j] = c
    buf = io.StringIO()
    np.savetxt(buf, table, fmt=fmts, delimiter=",")
    return buf.getvalue()


class RecordingWriter:
    """Streams a recording to disk as it arrives; atomic rename on :meth:`finalize`.

    Parameters
    ----------
    path : final path (``.csv``); rows go to ``path + '.partial'`` until finalised
    meta : metadata written as ``# key: value`` lines (``complete: false`` is added)
    extra_columns : names of extra columns written after the stage's required ones
    fs_hz : tick rate, Hz (for the ``t_s`` column)
    stage : ``linear`` (t_s, drive_v, x_m) or ``planar`` (t_s, drive1..3_v, x_m, y_m, theta_rad);
        a planar file gets ``# stage: planar``
    """

    def __init__(self, path: str | os.PathLike, meta: Mapping[str, object], extra_columns: Iterable[str] = (),
                 fs_hz: float = 20000.0, stage: str = "linear"):
        if stage not in STAGES:
            raise ValueError(f"stage {stage!r} unknown (expected {' or '.join(STAGES)})")
        self.stage = stage
        self.columns = STAGE_COLUMNS[stage]
        self.path = Path(path)
        self.partial_path = self.path.with_name(self.path.name + PARTIAL_SUFFIX)
        self.fs_hz = float(fs_hz)
        self.extra_columns = tuple(extra_columns)
        self.rows = 0
        self.meta = {"stage": "planar", **meta} if stage == "planar" else dict(meta)
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self._fh = open(self.partial_path, "w", encoding="utf-8", newline="\n")
        except OSError as exc:
            raise RecordingError(f"cannot write {self.path}: {exc.strerror or exc}") from None
        self._fh.write(_format_meta({**self.meta, "complete": "false"}))
        self._fh.write(",".join(self.columns + self.extra_columns) + "\n")
        self._fh.flush()

    def append(self, drive_v: np.ndarray, x_m: np.ndarray, **extra: np.ndarray) -> None:
        """Append linear rows (one per tick, in order); flushed to disk at once so a crash keeps them."""
        self.append_columns(drive_v=drive_v, x_m=x_m, **extra)

    def append_planar(self, drive_v: np.ndarray, pose: np.ndarray, **extra: np.ndarray) -> None:
        """Append planar rows: ``drive_v`` (n, 3) V, ``pose`` (n, 3) x_m, y_m, theta_rad."""
        d, p = np.asarray(drive_v), np.asarray(pose)
        self.append_columns(drive1_v=d[:, 0], drive2_v=d[:, 1], drive3_v=d[:, 2], x_m=p[:, 0], y_m=p[:, 1],
                            theta_rad=p[:, 2], **extra)

    def append_columns(self, **cols: np.ndarray) -> None:
        """Append rows given every required column but ``t_s`` and every extra column, by name."""
        names = self.columns[1:] + self.extra_columns
        missing = [c for c in names if c not in cols]
        if missing:
            raise ValueError(f"append: missing column(s) {', '.join(missing)}")
        n = len(cols[names[0]])
        if n == 0:
            return
        t = (self.rows + np.arange(n)) / self.fs_hz
        self._fh.write(_format_rows({"t_s": t, **{c: cols[c] for c in names}}))
        self._fh.flush()
        self.rows += n

    def finalize(self, **more_meta: object) -> Path:
        """Rewrite the header as complete and atomically move the file into place."""
        self._fh.close()
        meta = {**self.meta, **more_meta, "complete": "true"}
        tmp = self.path.with_name(self.path.name + ".tmp")
        with open(self.partial_path, "r", encoding="utf-8") as src, open(tmp, "w", encoding="utf-8", newline="\n") as dst:
            for line in src:
                if not line.startswith("#"):
                    dst.write(_format_meta(meta))
                    dst.write(line)
                    break
            for line in src:
                dst.write(line)
            dst.flush()
            os.fsync(dst.fileno())
        os.replace(tmp, self.path)
        os.unlink(self.partial_path)
        return self.path

    def abandon(self, reason: str) -> Path:
        """Close after a fault: keep the partial file (``complete: false``) with the reason appended."""
        if not self._fh.closed:
            self._fh.flush()
            self._fh.close()
        with open(self.partial_path, "a", encoding="utf-8") as fh:
            fh.write(f"# incomplete: {reason}\n")
        return self.partial_path

    def close(self) -> None:
        if not self._fh.closed:
            self._fh.close()


def write_recording(path: str | os.PathLike, rec: "Recording | PlanarRecording") -> Path:
    """Write a whole recording (linear or planar) at once (atomically)."""
    extra_names = list(rec.extra)
    w = RecordingWriter(path, rec.meta, extra_names, fs_hz=rec.fs_hz if rec.meta.get("fs_hz") else 20000.0,
                        stage=rec.stage)
    if rec.stage == "planar":
        w.append_planar(rec.drive_v, rec.pose, **rec.extra)
    else:
        w.append(rec.drive_v, rec.x_m, **rec.extra)
    return w.finalize()


def peek_stage(path: str | os.PathLike) -> str:
    """The stage a recording file declares in its leading metadata (``linear`` if none); RecordingError if unreadable."""
    p = Path(path)
    meta: dict[str, str] = {}
    try:
        with open(p, encoding="utf-8-sig", errors="replace") as fh:
            for line in fh:
                s = line.strip()
                if s and not s.startswith("#"):
                    break
                key, sep, value = s[1:].partition(":")
                if sep:
                    meta.setdefault(key.strip().lower(), value.strip())
    except OSError as exc:
        raise RecordingError(f"{p}: cannot read ({exc.strerror or exc})") from None
    try:
        return stage_of(meta)
    except RecordingError as exc:
        raise RecordingError(f"{p}: {exc}") from None


def read_recording(path: str | os.PathLike, stage: str | None = "linear") -> "Recording | PlanarRecording":
    """Read a recording in the documented CSV format (from any tool); raises RecordingError.

    ``stage``: the stage the caller reads (``linear`` -> :class:`Recording`, ``planar`` ->
    :class:`PlanarRecording`); a file of the other stage is refused in one line. ``None`` reads
    either and returns the matching class.
    """
    p = Path(path)
    try:
        raw = p.read_text(encoding="utf-8-sig")
    except FileNotFoundError:
        raise RecordingError(f"{p}: no such file") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise RecordingError(f"{p}: cannot read ({exc})") from None
    meta: dict[str, str] = {}
    header: list[str] | None = None
    rows: list[list[str]] = []
    for lineno, line in enumerate(raw.splitlines(), 1):
        s = line.strip()
        if not s:
            continue
        if s.startswith("#"):
            body = s[1:].strip()
            if ":" in body:
                key, _, value = body.partition(":")
                key = key.strip().lower()
                # metadata belongs before the header; the one trailer we write is "incomplete"
                if key and (header is None or key == "incomplete"):
                    meta.setdefault(key, value.strip())
            continue
        if header is None:
            try:
                file_stage = stage_of(meta)
            except RecordingError as exc:
                raise RecordingError(f"{p}: {exc}") from None
            if stage is not None and file_stage != stage:
                raise RecordingError(f"{p}: a {file_stage} recording (# stage: {file_stage}); this reads {stage} recordings")
            required = STAGE_COLUMNS[file_stage]
            header = [h.strip().lower() for h in s.split(",")]
            missing = [c for c in required if c not in header]
            if missing:
                raise RecordingError(f"{p}: header lacks column(s) {', '.join(missing)} (line {lineno})")
            continue
        fields_ = s.split(",")
        if len(fields_) < len(header):
            raise RecordingError(f"{p}: line {lineno} has {len(fields_)} fields, header has {len(header)}")
        rows.append(fields_)
    if header is None:
        want = STAGE_COLUMNS[stage or "linear"]
        raise RecordingError(f"{p}: no header line with {','.join(want)}")
    try:
        data = np.array(rows, dtype=np.float64).reshape(len(rows), -1)[:, : len(header)] if rows else np.zeros((0, len(header)))
    except ValueError:
        bad = next(i for i, r in enumerate(rows) if not _row_ok(r))
        raise RecordingError(f"{p}: row {bad + 1} is not numeric: {','.join(rows[bad])[:60]}") from None
    cols = {h: data[:, j] for j, h in enumerate(header)}
    required = STAGE_COLUMNS[stage_of(meta)]
    if not np.all(np.isfinite(data[:, [header.index(c) for c in required]])):
        raise RecordingError(f"{p}: non-finite value in {', '.join(required)}")
    extra = {h: v for h, v in cols.items() if h not in required}
    if required is PLANAR_COLUMNS:
        drive = np.column_stack([cols["drive1_v"], cols["drive2_v"], cols["drive3_v"]])
        pose = np.column_stack([cols["x_m"], cols["y_m"], cols["theta_rad"]])
        return PlanarRecording(meta=meta, t_s=cols["t_s"], drive_v=drive, pose=pose, extra=extra, name=p.stem)
    return Recording(meta=meta, t_s=cols["t_s"], drive_v=cols["drive_v"], x_m=cols["x_m"], extra=extra, name=p.stem)


def _row_ok(r: list[str]) -> bool:
    try:
        [float(x) for x in r]
        return True
    except ValueError:
        return False


def read_recordings(paths) -> list[Recording]:
    """Recordings from files and folders (a folder: its ``*.csv`` files, sorted by name).

    Names are made unique (``name#i``) so reports can key by them.
    """
    recs: list[Recording] = []
    for p in map(Path, paths):
        if p.is_dir():
            files = sorted(p.glob("*.csv"))
            if not files:
                raise RecordingError(f"{p}: no recordings (*.csv) in this folder")
            recs.extend(read_recording(f) for f in files)
        elif p.exists():
            recs.append(read_recording(p))
        else:
            raise RecordingError(f"{p}: no such file or folder")
    names = [r.name for r in recs]
    for i, r in enumerate(recs):
        if names.count(r.name) > 1:
            r.name = f"{r.name}#{i}"
    return recs
