"""Recordings: the documented CSV format (docs/recording-format.md).

UTF-8 CSV; optional leading ``# key: value`` metadata lines; a header; one row per tick with at
least ``t_s``, ``drive_v``, ``x_m``. Extra columns are kept but not required. Readers accept files
written by other tools (any column order, extra columns, CRLF, blank lines, missing metadata).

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

REQUIRED_COLUMNS = ("t_s", "drive_v", "x_m")
PARTIAL_SUFFIX = ".partial"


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


def _format_meta(meta: Mapping[str, object]) -> str:
    lines = []
    for k, v in meta.items():
        text = str(v).replace("\n", " ")
        lines.append(f"# {k}: {text}\n")
    return "".join(lines)


def _format_rows(t_s, drive_v, x_m, extra: Mapping[str, np.ndarray]) -> str:
    """CSV rows: t_s to 10 us, drive_v to 0.1 mV, x_m with 7 significant digits (< 0.01 count)."""
    cols = [np.asarray(t_s), np.asarray(drive_v), np.asarray(x_m)] + [np.asarray(v) for v in extra.values()]
    if len(cols[0]) == 0:
        return ""
    fmts = ["%.5f", "%.4f", "%.6e"] + ["%d" if np.issubdtype(c.dtype, np.integer) else "%.9g" for c in cols[3:]]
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
    extra_columns : names of extra integer columns written after the three required ones
    fs_hz : tick rate, Hz (for the ``t_s`` column)
    """

    def __init__(self, path: str | os.PathLike, meta: Mapping[str, object], extra_columns: Iterable[str] = (), fs_hz: float = 20000.0):
        self.path = Path(path)
        self.partial_path = self.path.with_name(self.path.name + PARTIAL_SUFFIX)
        self.fs_hz = float(fs_hz)
        self.extra_columns = tuple(extra_columns)
        self.rows = 0
        self.meta = dict(meta)
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self._fh = open(self.partial_path, "w", encoding="utf-8", newline="\n")
        except OSError as exc:
            raise RecordingError(f"cannot write {self.path}: {exc.strerror or exc}") from None
        self._fh.write(_format_meta({**self.meta, "complete": "false"}))
        self._fh.write(",".join(REQUIRED_COLUMNS + self.extra_columns) + "\n")
        self._fh.flush()

    def append(self, drive_v: np.ndarray, x_m: np.ndarray, **extra: np.ndarray) -> None:
        """Append rows (one per tick, in order); flushed to disk at once so a crash keeps them."""
        n = len(x_m)
        if n == 0:
            return
        t = (self.rows + np.arange(n)) / self.fs_hz
        cols = {name: extra[name] for name in self.extra_columns}
        self._fh.write(_format_rows(t, drive_v, x_m, cols))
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


def write_recording(path: str | os.PathLike, rec: Recording) -> Path:
    """Write a whole recording at once (atomically)."""
    extra_names = list(rec.extra)
    w = RecordingWriter(path, rec.meta, extra_names, fs_hz=rec.fs_hz if rec.meta.get("fs_hz") else 20000.0)
    w.append(rec.drive_v, rec.x_m, **rec.extra)
    return w.finalize()


def read_recording(path: str | os.PathLike) -> Recording:
    """Read a recording in the documented CSV format (from any tool); raises RecordingError."""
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
            header = [h.strip().lower() for h in s.split(",")]
            missing = [c for c in REQUIRED_COLUMNS if c not in header]
            if missing:
                raise RecordingError(f"{p}: header lacks column(s) {', '.join(missing)} (line {lineno})")
            continue
        fields_ = s.split(",")
        if len(fields_) < len(header):
            raise RecordingError(f"{p}: line {lineno} has {len(fields_)} fields, header has {len(header)}")
        rows.append(fields_)
    if header is None:
        raise RecordingError(f"{p}: no header line with t_s,drive_v,x_m")
    try:
        data = np.array(rows, dtype=np.float64).reshape(len(rows), -1)[:, : len(header)] if rows else np.zeros((0, len(header)))
    except ValueError:
        bad = next(i for i, r in enumerate(rows) if not _row_ok(r))
        raise RecordingError(f"{p}: row {bad + 1} is not numeric: {','.join(rows[bad])[:60]}") from None
    cols = {h: data[:, j] for j, h in enumerate(header)}
    if not np.all(np.isfinite(data[:, [header.index(c) for c in REQUIRED_COLUMNS]])):
        raise RecordingError(f"{p}: non-finite value in t_s, drive_v or x_m")
    extra = {h: v for h, v in cols.items() if h not in REQUIRED_COLUMNS}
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
