import numpy as np
import pytest

from idmbench.errors import RecordingError
from idmbench.recording import RecordingWriter, read_recording


def test_streamed_recording_roundtrips_and_finalises_atomically(tmp_path):
    path = tmp_path / "r.csv"
    w = RecordingWriter(path, {"setup": "piezo", "fs_hz": 20000, "optics_n": 128}, ("da_code", "word"))
    assert w.partial_path.exists() and not path.exists()
    x = np.arange(50) * 4.94e-9
    w.append(np.full(50, 3.9216), x, da_code=np.full(50, 10, np.uint8), word=np.arange(50, dtype=np.uint32) | np.uint32(1 << 31))
    w.append(np.zeros(10), np.zeros(10), da_code=np.zeros(10, np.uint8), word=np.zeros(10, np.uint32))
    out = w.finalize(samples=60)
    assert out == path and path.exists() and not w.partial_path.exists()
    r = read_recording(path)
    assert r.setup == "piezo" and r.fs_hz == 20000 and r.meta["complete"] == "true" and r.meta["samples"] == "60"
    assert len(r) == 60 and np.allclose(r.x_m[:50], x, rtol=1e-6, atol=1e-15)
    assert r.t_s[1] == pytest.approx(5e-5) and r.extra["word"][1] == (1 << 31) + 1


def test_abandoned_recording_is_kept_and_readable(tmp_path):
    w = RecordingWriter(tmp_path / "f.csv", {"setup": "idm"})
    w.append(np.ones(5), np.arange(5) * 1e-9)
    kept = w.abandon("laser invalid at tick 5")
    r = read_recording(kept)
    assert len(r) == 5 and r.meta["complete"] == "false" and "tick 5" in r.meta["incomplete"]


def test_reader_accepts_foreign_files(tmp_path):
    p = tmp_path / "other.csv"
    p.write_text("# Setup: IDM\r\n# vendor: someone\r\n\r\nx_m,t_s,extra,drive_v\r\n1e-9,0,7,0\r\n2e-9,0.00005,7,1.5\r\n")
    r = read_recording(p)
    assert r.setup == "idm" and r.fs_hz == pytest.approx(20000) and r.x_m.tolist() == [1e-9, 2e-9]
    assert r.drive_v.tolist() == [0, 1.5] and r.extra["extra"].tolist() == [7, 7]


@pytest.mark.parametrize(
    "text, msg",
    [("t_s,drive_v\n0,0\n", "lacks column"), ("# only: meta\n", "no header"), ("t_s,drive_v,x_m\n0,a,0\n", "not numeric"),
     ("t_s,drive_v,x_m\n0,0\n", "fields"), ("t_s,drive_v,x_m\n0,nan,0\n", "non-finite")],
)
def test_bad_files_give_one_clear_error(tmp_path, text, msg):
    p = tmp_path / "bad.csv"
    p.write_text(text)
    with pytest.raises(RecordingError, match=msg):
        read_recording(p)


def test_missing_file(tmp_path):
    with pytest.raises(RecordingError, match="no such file"):
        read_recording(tmp_path / "nope.csv")


def test_planar_round_trip_and_stage_checks(tmp_path):
    from idmbench.recording import PlanarRecording, write_recording

    n = 5
    drive = np.column_stack([np.linspace(0, 100, n), np.zeros(n), np.full(n, 50.0)])
    pose = np.column_stack([np.arange(n) * 1e-7, -np.arange(n) * 2e-7, np.arange(n) * 1.2345678e-6])
    rec = PlanarRecording(meta={"fs_hz": "20000"}, t_s=np.arange(n) / 20000, drive_v=drive, pose=pose,
                          extra={"word_x": np.arange(n, dtype=np.uint32) + (1 << 31)})
    path = write_recording(tmp_path / "p.csv", rec)
    text = path.read_text()
    assert "# stage: planar\n" in text and "t_s,drive1_v,drive2_v,drive3_v,x_m,y_m,theta_rad,word_x\n" in text
    back = read_recording(path, stage="planar")
    assert back.stage == "planar" and back.drive_v.shape == (n, 3)
    assert np.allclose(back.pose, pose, rtol=1e-8, atol=0) and back.extra["word_x"][-1] == (1 << 31) + 4
    assert read_recording(path, stage=None).stage == "planar"
    with pytest.raises(RecordingError, match="a planar recording"):
        read_recording(path)  # a linear reader refuses it in one line
    lin = tmp_path / "l.csv"
    lin.write_text("t_s,drive_v,x_m\n0,0,0\n")
    with pytest.raises(RecordingError, match="a linear recording"):
        read_recording(lin, stage="planar")
    bad = tmp_path / "b.csv"
    bad.write_text("# stage: spherical\nt_s,drive_v,x_m\n0,0,0\n")
    with pytest.raises(RecordingError, match="stage 'spherical' unknown"):
        read_recording(bad, stage=None)


def _write_chunks(path, known, finalize_meta=None, n=3000):
    rng = np.random.default_rng(5)
    drive = np.round(rng.integers(0, 256, n) * 100.0 / 255.0, 12)
    x = np.cumsum(rng.normal(0, 1e-8, n))
    words = rng.integers(0, 2**32, n).astype(np.uint32)
    w = RecordingWriter(path, {"source": "test", "cycles": 3}, ["word"], final_meta_known=known)
    for a in range(0, n, 1000):
        w.append(drive[a:a + 1000], x[a:a + 1000], word=words[a:a + 1000])
    return w, w.finalize(**(finalize_meta or {}))


def test_finished_file_written_alongside_is_the_same_file(tmp_path):
    # final_meta_known: the finished CSV is written as rows arrive and linked at finalize;
    # the bytes are those of the copying path, no other file is left behind
    _, copied = _write_chunks(tmp_path / "a" / "r.csv", known=False)
    w, linked = _write_chunks(tmp_path / "b" / "r.csv", known=True)
    assert linked.read_bytes() == copied.read_bytes()
    assert "# complete: true\n" in linked.read_text()
    assert sorted(p.name for p in linked.parent.iterdir()) == ["r.csv"]
    # finalize adding metadata after all: the rows are copied under the new header
    _, more = _write_chunks(tmp_path / "c" / "r.csv", known=True, finalize_meta={"samples": 3000})
    _, want = _write_chunks(tmp_path / "d" / "r.csv", known=False, finalize_meta={"samples": 3000})
    assert more.read_bytes() == want.read_bytes() and "# samples: 3000\n" in more.read_text()
    assert sorted(p.name for p in more.parent.iterdir()) == ["r.csv"]


def test_abandoned_writer_with_finished_file_alongside_keeps_only_the_partial(tmp_path):
    w = RecordingWriter(tmp_path / "r.csv", {"source": "test"}, ["word"], final_meta_known=True)
    w.append(np.zeros(10), np.ones(10), word=np.arange(10))
    kept = w.abandon("link lost")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["r.csv.partial"]
    rec = read_recording(kept)
    assert rec.meta["complete"] == "false" and rec.meta["incomplete"] == "link lost" and len(rec) == 10


@pytest.mark.parametrize("broken", ["_open_unnamed", "_link_unnamed"])
def test_finished_file_alongside_falls_back_to_the_copy(tmp_path, monkeypatch, broken):
    # no O_TMPFILE (another OS, a file system without it) or the link refused: copied as before
    import idmbench.recording as R

    _, want = _write_chunks(tmp_path / "a" / "r.csv", known=False)
    monkeypatch.setattr(R, broken, lambda *a: None if broken == "_open_unnamed" else False)
    _, got = _write_chunks(tmp_path / "b" / "r.csv", known=True)
    assert got.read_bytes() == want.read_bytes()
    assert sorted(p.name for p in got.parent.iterdir()) == ["r.csv"]
