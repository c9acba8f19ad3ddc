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

For long runs a binary format is an option: a path ending ``.h5``/``.hdf5`` is written and read
as HDF5 (h5py, optional): the same columns at full precision, one dataset each, the metadata as
``meta:KEY`` attributes. Every reader (``read_recording``, ``read_recordings``) takes both; CSV
stays the default and the interchange format.
"""

from __future__ import annotations

import io
import os
import shutil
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
FORMAT_BLOCK_ROWS = 1 << 16
"""Rows formatted at a time by the CSV writer (a few MB of text)."""
LINEAR_SETUPS = ("idm", "piezo")
"""``# setup`` of a linear recording: slider measured (idm) or the clamped piezo rig."""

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


def planar_columns(drive_v: np.ndarray, pose: np.ndarray) -> dict[str, np.ndarray]:
    """The required planar columns after ``t_s`` of drives (n, 3) V and poses (n, 3)."""
    d, p = np.asarray(drive_v), np.asarray(pose)
    return {"drive1_v": d[:, 0], "drive2_v": d[:, 1], "drive3_v": d[:, 2], "x_m": p[:, 0], "y_m": p[:, 1],
            "theta_rad": p[:, 2]}


def stage_of(meta: Mapping[str, str]) -> str:
    """The stage a recording's metadata declares (``linear`` when absent); raises on an unknown one."""
    stage = str(meta.get("stage", "linear")).strip().lower() or "linear"
    if stage not in STAGES:
        raise RecordingError(f"stage {stage!r} unknown (expected {' or '.join(STAGES)})")
    return stage


def _pandas():
    try:
        import pandas
    except ImportError:
        raise RecordingError("to_pandas() needs pandas, which is not installed (pip install pandas)") from None
    return pandas


def _frame(rec, columns: dict):
    """A DataFrame of the recording's columns (SI units, one row per tick), ``attrs``: meta, stage, name."""
    df = _pandas().DataFrame({"t_s": rec.t_s, **columns, **rec.extra})
    df.attrs.update({"meta": dict(rec.meta), "stage": rec.stage, "name": rec.name})
    return df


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

    def to_pandas(self):
        """A pandas DataFrame: t_s, drive_v, x_m and the extra columns; ``df.attrs["meta"]`` the metadata.

        pandas is optional: RecordingError (one line) when it is not installed."""
        return _frame(self, {"drive_v": self.drive_v, "x_m": self.x_m})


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
        return planar_columns(self.drive_v, self.pose)

    def to_pandas(self):
        """A pandas DataFrame of the file's columns (t_s, drive1..3_v, x_m, y_m, theta_rad, extras);
        ``df.attrs["meta"]`` the metadata. RecordingError when pandas is not installed."""
        return _frame(self, self.columns())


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
    from idmbench._csvfmt import format_rows  # numba on first use only

    # byte for byte what np.savetxt(fmt=fmts, delimiter=",") writes for an object table of
    # the columns (integers exact, floats at their precision), ~10x faster
    return format_rows(cols, fmts).decode("ascii")


def _format_rows_savetxt(columns: Mapping[str, np.ndarray]) -> str:
    """The reference :func:`_format_rows` must equal (the writer before it was compiled)."""
    cols = [np.asarray(v) for v in columns.values()]
    if not cols or len(cols[0]) == 0:
        return ""
    fmts = [_column_format(name, c) for name, c in zip(columns, cols)]
    table = np.empty((len(cols[0]), len(cols)), dtype=object)
    for j, c in enumerate(cols):
        table[:, j] = c
    buf = io.StringIO()
    np.savetxt(buf, table, fmt=fmts, delimiter=",")
    return buf.getvalue()


HDF5_SUFFIXES = (".h5", ".hdf5")
"""File suffixes of the binary format (HDF5 via h5py, an optional dependency): one 1-D dataset
per column at full precision, the metadata as string attributes of the root group."""


def is_hdf5(path: str | os.PathLike) -> bool:
    """True when ``path`` names an HDF5 recording (``.h5``/``.hdf5``, also as ``.partial``)."""
    name = Path(path).name.lower()
    if name.endswith(PARTIAL_SUFFIX):
        name = name[: -len(PARTIAL_SUFFIX)]
    return name.endswith(HDF5_SUFFIXES)


def _h5py():
    try:
        import h5py  # optional, and ~0.1 s to import: only for .h5 recordings
    except ImportError:
        raise RecordingError("HDF5 recordings (.h5) need h5py: pip install h5py") from None
    return h5py


def _header(meta: Mapping[str, object], names: tuple[str, ...]) -> bytes:
    return (_format_meta(meta) + ",".join(names) + "\n").encode("utf-8")


def _open_unnamed(folder: Path):
    """An unnamed file in ``folder`` (Linux O_TMPFILE: gone if the process dies), opened for
    binary writing and linkable by :func:`_link_unnamed`; None where unsupported."""
    flag = getattr(os, "O_TMPFILE", None)
    if flag is None or not os.path.isdir("/proc/self/fd"):
        return None
    try:
        fd = os.open(folder, flag | os.O_WRONLY, 0o666)
    except OSError:
        return None
    return open(fd, "wb")


def _link_unnamed(fh, path: Path) -> bool:
    """Give the unnamed file ``fh`` the name ``path`` (replacing a stale one); False if refused."""
    try:
        if os.path.lexists(path):
            os.unlink(path)
        folder = os.open(path.parent, os.O_RDONLY | os.O_DIRECTORY)
        try:
            # a dir fd makes os.link call linkat(..., AT_SYMLINK_FOLLOW): the file behind the
            # /proc link, not the link itself
            os.link(f"/proc/self/fd/{fh.fileno()}", path.name, dst_dir_fd=folder, follow_symlinks=True)
        finally:
            os.close(folder)
    except OSError:
        return False
    return True


class _Syncer:
    """``fdatasync`` of one file on a worker thread, asked for after each chunk: the file reaches
    the disk as rows arrive (so the final ``fsync`` has little left to wait for) without the
    writer waiting on the disk. Requests made while a sync runs are merged into the next one.
    An error of a sync is raised by the next :meth:`request` or by :meth:`stop`."""

    def __init__(self, fileno: int):
        import threading

        self._fd = fileno
        self._wanted = threading.Event()
        self._stopping = False
        self.error: OSError | None = None
        self._thread = threading.Thread(target=self._work, name="recording-sync", daemon=True)
        self._thread.start()

    def _work(self) -> None:
        while True:
            self._wanted.wait()
            self._wanted.clear()
            if self._stopping:
                return
            try:
                os.fdatasync(self._fd)
            except OSError as exc:
                self.error = exc
                return

    def request(self) -> None:
        if self.error is not None:
            raise self.error
        self._wanted.set()

    def stop(self) -> None:
        """Wait for the sync under way (none is started after it); raise its error, if any."""
        if self._thread.is_alive():
            self._stopping = True
            self._wanted.set()
            self._thread.join()
        if self.error is not None:
            raise self.error


class _CsvSink:
    """The CSV file behind a RecordingWriter (the default, documented interchange format).

    Rows are formatted by one compiled :class:`~idmbench._csvfmt.RowFormatter` a block at a
    time into a reused buffer and written from it as they are (binary file: no str copies).

    ``final_meta`` (the metadata finalize will write, when known from the start): the finished
    file is also written as the rows arrive, unnamed and synced chunk by chunk, so that
    ``complete`` only links it instead of copying and syncing every row at the end.
    """

    def __init__(self, partial: Path, meta: Mapping[str, object], names: tuple[str, ...],
                 final_meta: Mapping[str, object] | None = None):
        self._fh = open(partial, "wb")
        self._fh.write(_header({**meta, "complete": "false"}, names))
        self._fh.flush()
        self._names = names
        self._fmt = None  # made for the columns' dtypes at the first block
        self._dtypes: list = []
        self._final = None
        self._syncer = None
        if final_meta is not None:
            self._final = _open_unnamed(partial.parent)
            self._final_header = _header(final_meta, names)
            if self._final is not None:
                self._final.write(self._final_header)
                self._syncer = _Syncer(self._final.fileno())

    def write(self, cols: Mapping[str, np.ndarray]) -> None:
        arrays = [np.asarray(cols[k]) for k in self._names]
        dtypes = [a.dtype for a in arrays]
        if self._fmt is None or dtypes != self._dtypes:
            from idmbench._csvfmt import RowFormatter  # numba on first use only

            self._fmt = RowFormatter([_column_format(k, a) for k, a in zip(self._names, arrays)], dtypes)
            self._dtypes = dtypes
        # formatted a block at a time: memory bounded by the block, whatever the chunk size
        n = len(arrays[0])
        for a in range(0, n, FORMAT_BLOCK_ROWS):
            rows = self._fmt.format([c[a:a + FORMAT_BLOCK_ROWS] for c in arrays])
            self._fh.write(rows)
            if self._final is not None:
                self._final.write(rows)
        self._fh.flush()
        if self._final is not None:
            self._final.flush()
            self._syncer.request()  # on the disk as we go, not all at finalize

    def close(self) -> None:
        if not self._fh.closed:
            self._fh.close()

    def _stop_syncing(self) -> None:
        syncer, self._syncer = self._syncer, None
        if syncer is not None:
            syncer.stop()

    def discard(self) -> None:
        """Close the unnamed finished file, if any (it vanishes)."""
        if self._final is not None:
            try:
                self._stop_syncing()
            except OSError:
                pass  # the file is dropped: its sync does not matter
            self._final.close()
            self._final = None

    def complete(self, partial: Path, tmp: Path, meta: Mapping[str, object]) -> None:
        final, self._final = self._final, None
        if final is not None:
            try:
                self._stop_syncing()
                if _header(meta, self._names) == self._final_header:
                    final.flush()
                    os.fsync(final.fileno())
                    if _link_unnamed(final, tmp):
                        return
            finally:
                final.close()
        # rewrite the metadata lines, then copy the rows as they are
        with open(partial, "rb") as src, open(tmp, "wb") as dst:
            for line in src:
                if not line.startswith(b"#"):
                    dst.write(_format_meta(meta).encode("utf-8"))
                    dst.write(line)
                    break
            shutil.copyfileobj(src, dst, 1 << 20)
            dst.flush()
            os.fsync(dst.fileno())

    def mark_incomplete(self, partial: Path, reason: str) -> None:
        with open(partial, "a", encoding="utf-8") as fh:
            fh.write(f"# incomplete: {reason}\n")


class _Hdf5Sink:
    """An HDF5 file behind a RecordingWriter: resizable per-column datasets, flushed per chunk."""

    def __init__(self, partial: Path, meta: Mapping[str, object], names: tuple[str, ...]):
        self._h5 = _h5py().File(partial, "w")
        self._names = names
        self._set_meta({**meta, "complete": "false"})
        self._h5.attrs["columns"] = ",".join(names)

    def _set_meta(self, meta: Mapping[str, object]) -> None:
        for k, v in meta.items():
            self._h5.attrs[f"meta:{k}"] = str(v).replace("\n", " ")

    def write(self, cols: Mapping[str, np.ndarray]) -> None:
        for name in self._names:
            col = np.ascontiguousarray(cols[name])
            if name not in self._h5:
                self._h5.create_dataset(name, data=col, maxshape=(None,), chunks=(1 << 14,))
                continue
            ds = self._h5[name]
            n0 = ds.shape[0]
            ds.resize((n0 + len(col),))
            ds[n0:] = col
        self._h5.flush()

    def close(self) -> None:
        if self._h5.id.valid:
            self._h5.close()

    def discard(self) -> None:
        pass

    def complete(self, partial: Path, tmp: Path, meta: Mapping[str, object]) -> None:
        with _h5py().File(partial, "a") as h5:
            for k in [k for k in h5.attrs if k.startswith("meta:")]:
                del h5.attrs[k]
            for k, v in meta.items():
                h5.attrs[f"meta:{k}"] = str(v).replace("\n", " ")
        with open(partial, "rb") as fh:
            os.fsync(fh.fileno())
        os.replace(partial, tmp)

    def mark_incomplete(self, partial: Path, reason: str) -> None:
        with _h5py().File(partial, "a") as h5:
            h5.attrs["meta:incomplete"] = reason


class RecordingWriter:
    """Streams a recording to disk as it arrives; atomic rename on :meth:`finalize`.

    Parameters
    ----------
    path : final path: ``.csv`` (the default format) or ``.h5``/``.hdf5`` (binary, needs h5py;
        for long runs); rows go to ``path + '.partial'`` until finalised
    meta : metadata written as ``# key: value`` lines (``complete: false`` is added)
    extra_columns : names of extra columns written after the stage's required ones
    fs_hz : tick rate, Hz (for the ``t_s`` column)
    stage : ``linear`` (t_s, drive_v, x_m) or ``planar`` (t_s, drive1..3_v, x_m, y_m, theta_rad);
        a planar file gets ``# stage: planar``
    final_meta_known : True when :meth:`finalize` will add no metadata (``sim``, a whole
        recording): the finished CSV is then written alongside as rows arrive (an unnamed file,
        Linux), so finalize links it instead of copying every row; otherwise (or should
        finalize add metadata after all) the rows are copied from the partial file as usual
    """

    def __init__(self, path: str | os.PathLike, meta: Mapping[str, object], extra_columns: Iterable[str] = (),
                 fs_hz: float = 20000.0, stage: str = "linear", final_meta_known: bool = False):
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
        sink = _Hdf5Sink if is_hdf5(self.path) else _CsvSink
        if sink is _CsvSink:
            # Load the compiled formatter now, before the file exists and a run starts: its
            # first call imports numba and loads the kernels (~0.5 s), too long a pause once
            # the device is streaming.
            _format_rows({n: (np.zeros(1) if n in COLUMN_FORMATS else np.zeros(1, dtype=np.int64))
                          for n in self.columns + self.extra_columns})
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            names = self.columns + self.extra_columns
            if sink is _CsvSink and final_meta_known:
                self._sink = sink(self.partial_path, self.meta, names, final_meta={**self.meta, "complete": "true"})
            else:
                self._sink = sink(self.partial_path, self.meta, names)
        except OSError as exc:
            raise RecordingError(f"cannot write {self.path}: {exc.strerror or exc}") from None

    def append(self, drive_v: np.ndarray, x_m: np.ndarray, **extra: np.ndarray) -> None:
        """Append linear rows (one per tick, in order); flushed to disk at once so a crash keeps them."""
        self.append_columns(drive_v=drive_v, x_m=x_m, **extra)

    def append_planar(self, drive_v: np.ndarray, pose: np.ndarray, **extra: np.ndarray) -> None:
        """Append planar rows: ``drive_v`` (n, 3) V, ``pose`` (n, 3) x_m, y_m, theta_rad."""
        self.append_columns(**planar_columns(drive_v, pose), **extra)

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
        try:
            self._sink.write({"t_s": t, **{c: cols[c] for c in names}})
        except OSError as exc:  # disk full, I/O error (also of a sync under way): one line
            raise RecordingError(f"cannot write {self.path}: {exc.strerror or exc}") from None
        self.rows += n

    def finalize(self, **more_meta: object) -> Path:
        """Rewrite the header as complete and atomically move the file into place."""
        meta = {**self.meta, **more_meta, "complete": "true"}
        tmp = self.path.with_name(self.path.name + ".tmp")
        try:
            self._sink.close()
            self._sink.complete(self.partial_path, tmp, meta)
            os.replace(tmp, self.path)
        except OSError as exc:
            self._sink.discard()
            try:
                os.unlink(tmp)
            except OSError:
                pass
            raise RecordingError(f"cannot write {self.path}: {exc.strerror or exc}; "
                                 f"the {self.rows} rows are kept in {self.partial_path}") from None
        if self.partial_path.exists():
            os.unlink(self.partial_path)
        return self.path

    def abandon(self, reason: str) -> Path:
        """Close after a fault: keep the partial file (``complete: false``) with the reason appended
        (when the disk still takes the line: the rows are kept either way)."""
        try:
            self._sink.close()
        except OSError:
            pass  # what reached the file stays; the header already says complete: false
        self._sink.discard()
        try:
            self._sink.mark_incomplete(self.partial_path, reason)
        except OSError:
            pass
        return self.partial_path

    def close(self) -> None:
        self._sink.close()
        self._sink.discard()


def write_recording(path: str | os.PathLike, rec: "Recording | PlanarRecording") -> Path:
    """Write a whole recording (linear or planar) at once (atomically)."""
    extra_names = list(rec.extra)
    w = RecordingWriter(path, rec.meta, extra_names, fs_hz=rec.fs_hz if rec.meta.get("fs_hz") else 20000.0,
                        stage=rec.stage, final_meta_known=True)
    if rec.stage == "planar":
        w.append_planar(rec.drive_v, rec.pose, **rec.extra)
    else:
        w.append(rec.drive_v, rec.x_m, **rec.extra)
    return w.finalize()


def peek_stage(path: str | os.PathLike) -> str:
    """The stage a recording file declares in its leading metadata (``linear`` if none); RecordingError if unreadable."""
    p = Path(path)
    meta: dict[str, str] = {}
    if is_hdf5(p):
        try:
            with _h5py().File(p, "r") as h5:
                meta = _hdf5_meta(h5)
        except OSError as exc:
            raise RecordingError(f"{p}: cannot read as HDF5 ({exc})") from None
        try:
            return stage_of(meta)
        except RecordingError as exc:
            raise RecordingError(f"{p}: {exc}") from None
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
    """Read a recording in the documented CSV format (from any tool), or an HDF5 one (``.h5``,
    ``.hdf5``, as :class:`RecordingWriter` writes it; needs h5py); raises RecordingError.

    ``stage``: the stage the caller reads (``linear`` -> :class:`Recording`, ``planar`` ->
    :class:`PlanarRecording`); a file of the other stage is refused in one line. ``None`` reads
    either and returns the matching class.
    """
    p = Path(path)
    if is_hdf5(p):
        return _read_hdf5(p, stage)
    try:
        raw = p.read_text(encoding="utf-8-sig")
    except FileNotFoundError:
        raise RecordingError(f"{p}: no such file") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise RecordingError(f"{p}: cannot read ({exc})") from None
    meta: dict[str, str] = {}
    header: list[str] | None = None
    rows: list[list[str]] = []
    row_lines: list[int] = []  # file line of each row, for messages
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
        rows.append(fields_[: len(header)])  # fields past the header's (a trailing comma) are ignored
        row_lines.append(lineno)
    if header is None:
        want = STAGE_COLUMNS[stage or "linear"]
        raise RecordingError(f"{p}: no header line with {','.join(want)}")
    try:
        data = np.array(rows, dtype=np.float64).reshape(len(rows), len(header)) if rows else np.zeros((0, len(header)))
    except ValueError:
        bad = next(i for i, r in enumerate(rows) if not _row_ok(r))
        raise RecordingError(f"{p}: line {row_lines[bad]} is not numeric: {','.join(rows[bad])[:60]}") from None
    return _from_columns(p, meta, {h: data[:, j] for j, h in enumerate(header)}, row_lines)


def _from_columns(p: Path, meta: dict[str, str], cols: dict[str, np.ndarray],
                  row_lines: list[int] | None = None) -> "Recording | PlanarRecording":
    """The recording of a file's metadata and columns (both formats), its required columns and
    metadata checked; ``row_lines``: the file line of each row (CSV), for messages."""
    required = STAGE_COLUMNS[stage_of(meta)]
    finite = np.all([np.isfinite(cols[c]) for c in required], axis=0) if len(cols["t_s"]) else np.ones(0, bool)
    if not np.all(finite):
        bad = int(np.argmin(finite))
        where = f"line {row_lines[bad]}" if row_lines else f"row {bad + 1}"
        raise RecordingError(f"{p}: {where}: non-finite value in {', '.join(required)}")
    _check_rate(p, meta, cols["t_s"])
    if required is LINEAR_COLUMNS and meta.get("setup", "idm").strip().lower() not in LINEAR_SETUPS:
        raise RecordingError(f"{p}: # setup: {meta['setup'][:40]!r} unknown (expected {' or '.join(LINEAR_SETUPS)})")
    extra = {h: v for h, v in cols.items() if h not in required}
    if required is PLANAR_COLUMNS:
        drive = np.column_stack([cols["drive1_v"], cols["drive2_v"], cols["drive3_v"]])
        pose = np.column_stack([cols["x_m"], cols["y_m"], cols["theta_rad"]])
        return PlanarRecording(meta=meta, t_s=cols["t_s"], drive_v=drive, pose=pose, extra=extra, name=p.stem)
    return Recording(meta=meta, t_s=cols["t_s"], drive_v=cols["drive_v"], x_m=cols["x_m"], extra=extra, name=p.stem)


def _hdf5_meta(h5) -> dict[str, str]:
    return {k[5:].strip().lower(): str(v) for k, v in h5.attrs.items() if k.startswith("meta:")}


def _read_hdf5(p: Path, stage: str | None) -> "Recording | PlanarRecording":
    h5py = _h5py()
    if not p.exists():
        raise RecordingError(f"{p}: no such file")
    try:
        with h5py.File(p, "r") as h5:
            meta = _hdf5_meta(h5)
            names = [n for n in str(h5.attrs.get("columns", "")).split(",") if n] or sorted(h5.keys())
            file_stage = stage_of(meta)
            if stage is not None and file_stage != stage:
                raise RecordingError(f"a {file_stage} recording (stage: {file_stage}); this reads {stage} recordings")
            missing = [c for c in STAGE_COLUMNS[file_stage] if c not in h5]
            if missing:
                raise RecordingError(f"lacks column(s) {', '.join(missing)}")
            cols = {n: np.asarray(h5[n][()]) for n in names if n in h5}
    except RecordingError as exc:
        raise RecordingError(f"{p}: {exc}") from None
    except (OSError, KeyError, ValueError) as exc:
        raise RecordingError(f"{p}: cannot read as HDF5 ({exc})") from None
    n = {len(c) for c in cols.values()}
    if len(n) > 1:
        # a crash between two columns' writes of one chunk: keep the rows every column has
        m = min(n)
        cols = {k: v[:m] for k, v in cols.items()}
    # the same numeric types as a CSV read (float64), raw integer columns kept exact
    cols = {k: (v.astype(np.float64) if v.dtype.kind == "f" else v) for k, v in cols.items()}
    return _from_columns(p, meta, cols)


def _check_rate(p: Path, meta: Mapping[str, str], t_s: np.ndarray) -> None:
    """The tick rate must be knowable: a positive ``# fs_hz``, or else increasing ``t_s``."""
    if "fs_hz" in meta:
        try:
            fs = float(meta["fs_hz"])
        except ValueError:
            fs = float("nan")
        if not (np.isfinite(fs) and fs > 0):
            raise RecordingError(f"{p}: # fs_hz: {meta['fs_hz'][:40]!r} is not a positive number")
    elif len(t_s) > 1:
        dt = float(np.median(np.diff(t_s)))
        if not dt > 0:
            raise RecordingError(f"{p}: no # fs_hz and t_s does not increase: the tick rate is unknown")


def _row_ok(r: list[str]) -> bool:
    try:
        [float(x) for x in r]
        return True
    except ValueError:
        return False


def read_recordings(paths) -> list[Recording]:
    """Recordings from files and folders (a folder: its ``*.csv`` and ``*.h5`` files, sorted by name).

    Names are made unique (``name#i``) so reports can key by them.
    """
    recs: list[Recording] = []
    for p in map(Path, paths):
        if p.is_dir():
            files = sorted(f for f in p.iterdir() if f.suffix.lower() in (".csv", *HDF5_SUFFIXES) and f.is_file())
            if not files:
                raise RecordingError(f"{p}: no recordings (*.csv) in this folder, nor HDF5 ones (*.h5)")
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
