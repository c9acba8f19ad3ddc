"""The optional binary recording format (HDF5, .h5): written and read like the CSV one."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("h5py")

from idmbench.errors import RecordingError  # noqa: E402
from idmbench.recording import (PlanarRecording, Recording, RecordingWriter, peek_stage,  # noqa: E402
                                read_recording, read_recordings, write_recording)


def _linear(n: int = 3000) -> Recording:
    rng = np.random.default_rng(5)
    return Recording(meta={"source": "test", "fs_hz": "20000", "setup": "idm"}, t_s=np.arange(n) / 20000.0,
                     drive_v=rng.integers(0, 256, n) * 100.0 / 255.0, x_m=rng.normal(0, 1e-5, n),
                     extra={"da_code": rng.integers(0, 256, n).astype(np.uint8),
                            "word": rng.integers(0, 2**32, n).astype(np.uint32)}, name="lin")


def test_streamed_h5_reads_back_exactly_like_its_csv(tmp_path):
    rec = _linear()
    w = RecordingWriter(tmp_path / "run.h5", rec.meta, ["da_code", "word"])
    for a in range(0, len(rec), 700):  # chunks, as a run streams them
        b = a + 700
        w.append(rec.drive_v[a:b], rec.x_m[a:b], da_code=rec.extra["da_code"][a:b], word=rec.extra["word"][a:b])
    assert (tmp_path / "run.h5.partial").exists() and not (tmp_path / "run.h5").exists()
    path = w.finalize(note="done")
    assert not (tmp_path / "run.h5.partial").exists()
    got = read_recording(path)
    assert isinstance(got, Recording) and got.name == "run"
    assert got.meta["complete"] == "true" and got.meta["note"] == "done" and got.meta["source"] == "test"
    # full precision: the very values written (the CSV keeps 7 significant digits)
    assert np.array_equal(got.x_m, rec.x_m) and np.array_equal(got.drive_v, rec.drive_v)
    assert np.array_equal(got.t_s, rec.t_s)
    assert np.array_equal(got.extra["word"], rec.extra["word"]) and got.extra["word"].dtype == np.uint32
    csv = read_recording(write_recording(tmp_path / "run.csv", rec))
    assert list(csv.extra) == list(got.extra) and len(csv) == len(got)
    np.testing.assert_allclose(csv.x_m, got.x_m, rtol=1e-6, atol=1e-30)


def test_abandoned_h5_keeps_the_rows_and_the_reason(tmp_path):
    rec = _linear(1000)
    w = RecordingWriter(tmp_path / "f.h5", rec.meta, [])
    w.append(rec.drive_v[:400], rec.x_m[:400])
    partial = w.abandon("link lost at tick 400")
    got = read_recording(partial)
    assert len(got) == 400 and got.meta["complete"] == "false"
    assert got.meta["incomplete"] == "link lost at tick 400"


def test_planar_h5_and_mixed_folders(tmp_path):
    n = 500
    rng = np.random.default_rng(2)
    pl = PlanarRecording(meta={"fs_hz": "20000"}, t_s=np.arange(n) / 20000.0, drive_v=rng.uniform(0, 100, (n, 3)),
                         pose=rng.normal(0, 1e-5, (n, 3)), extra={"word_x": np.arange(n, dtype=np.uint32)}, name="p")
    path = write_recording(tmp_path / "planar.hdf5", pl)
    assert peek_stage(path) == "planar"
    got = read_recording(path, stage=None)
    assert isinstance(got, PlanarRecording) and np.array_equal(got.pose, pl.pose)
    with pytest.raises(RecordingError, match="planar recording"):
        read_recording(path)  # a linear reader refuses it in one line
    folder = tmp_path / "mixed"
    folder.mkdir()
    write_recording(folder / "a.csv", _linear(200))
    write_recording(folder / "b.h5", _linear(300))
    recs = read_recordings([folder])
    assert [r.name for r in recs] == ["a", "b"] and [len(r) for r in recs] == [200, 300]


def test_bad_h5_is_one_clear_error(tmp_path):
    bad = tmp_path / "bad.h5"
    bad.write_text("not hdf5")
    with pytest.raises(RecordingError, match="cannot read as HDF5"):
        read_recording(bad)
    with pytest.raises(RecordingError, match="no such file"):
        read_recording(tmp_path / "missing.h5")
