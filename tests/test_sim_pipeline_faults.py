"""sim's pipeline when something fails: the writer thread's errors (disk full, a failed sync) and
Ctrl-C come out as one line, and every chunk made before is kept in the partial recording."""

from __future__ import annotations

import errno
import functools
import os
import threading

import pytest

import idmbench.experiment.simulate as simulate
import idmbench.recording as recording
from cli_in_process import run_cli_in_process
from idmbench.recording import read_recording

CHUNK = 2000
PIPELINE_THREADS = ("recording-writer", "recording-sync", "prefetch")


@pytest.fixture
def small_chunks(monkeypatch):
    """sim in chunks of CHUNK ticks (several chunks from a short run)."""
    monkeypatch.setattr(simulate, "run_in_stages", functools.partial(simulate.run_in_stages, chunk=CHUNK))


run_cli = run_cli_in_process


def sim(out) -> tuple[int, str]:
    return run_cli(["sim", "--cycles", "150", "--out", str(out), "--json"])  # 10,100 ticks: 6 chunks


def assert_kept(tmp_path, rows: int, reason: str) -> None:
    """Only the partial file is left, complete: false with the reason, its rows those of a good run."""
    assert sorted(p.name for p in tmp_path.iterdir()) == ["good.csv", "sim.csv.partial"]
    kept = read_recording(tmp_path / "sim.csv.partial")
    assert kept.meta["complete"] == "false" and reason in kept.meta["incomplete"]
    good = (tmp_path / "good.csv").read_bytes().split(b"\n")
    head = [ln for ln in good if not ln.startswith(b"#")][: rows + 1]  # column names and the rows
    body = [ln for ln in (tmp_path / "sim.csv.partial").read_bytes().split(b"\n") if ln and not ln.startswith(b"#")]
    assert body == head
    assert not [t.name for t in threading.enumerate() if t.name in PIPELINE_THREADS]


@pytest.fixture
def good(tmp_path, small_chunks):
    code, err = sim(tmp_path / "good.csv")
    assert code == 0, err


def test_disk_full_in_the_writer_thread_is_one_line_and_keeps_the_rows_written(tmp_path, monkeypatch, good):
    write, calls = recording._CsvSink.write, []

    def full_at_the_third(self, cols):
        calls.append(threading.current_thread().name)
        if len(calls) == 3:
            raise OSError(errno.ENOSPC, "No space left on device")
        write(self, cols)

    monkeypatch.setattr(recording._CsvSink, "write", full_at_the_third)
    code, err = sim(tmp_path / "sim.csv")
    lines = err.strip().splitlines()
    assert code == 1 and len(lines) == 1 and "Traceback" not in err, err
    assert "No space left on device" in lines[0] and f"the {2 * CHUNK} rows made are kept in" in lines[0]
    assert set(calls) == {"recording-writer"}  # formatted and written beside the plant
    assert_kept(tmp_path, 2 * CHUNK, "No space left on device")


def sync_with(monkeypatch, fdatasync) -> None:
    """os.fdatasync replaced by ``fdatasync``, and each chunk's sync request waits until the sync
    thread has run it: on a busy machine that thread may otherwise not run before the writer
    stops it (the final fsync then does the work), and the test would see no sync at all."""
    done = threading.Event()

    def noted(fd):
        try:
            fdatasync(fd)
        finally:
            done.set()

    request = recording._Syncer.request

    def request_and_wait(self):
        done.clear()
        request(self)
        assert done.wait(10.0), "the sync thread did not run the requested sync"

    monkeypatch.setattr(os, "fdatasync", noted)
    monkeypatch.setattr(recording._Syncer, "request", request_and_wait)


def test_a_failed_sync_is_one_line_and_keeps_the_partial_file(tmp_path, monkeypatch, good):
    def broken(fd):
        raise OSError(errno.EIO, "Input/output error")

    sync_with(monkeypatch, broken)
    code, err = sim(tmp_path / "sim.csv")
    lines = err.strip().splitlines()
    assert code == 1 and len(lines) == 1 and "Input/output error" in lines[0], err
    kept = read_recording(tmp_path / "sim.csv.partial")
    assert kept.meta["complete"] == "false" and len(kept) >= CHUNK and len(kept) % CHUNK == 0
    assert sorted(p.name for p in tmp_path.iterdir()) == ["good.csv", "sim.csv.partial"]
    assert not [t.name for t in threading.enumerate() if t.name in PIPELINE_THREADS]


def test_ctrl_c_keeps_every_chunk_made_before_it(tmp_path, monkeypatch, good):
    from idmbench.model.bench import BenchModel

    move, made = BenchModel.move, []

    def interrupted_at_the_fourth(self, v):
        if len(made) == 3:
            raise KeyboardInterrupt
        made.append(len(v))
        return move(self, v)

    monkeypatch.setattr(BenchModel, "move", interrupted_at_the_fourth)
    code, err = sim(tmp_path / "sim.csv")
    assert code == 130 and "Traceback" not in err and f"the {3 * CHUNK} rows made are kept in" in err, err
    assert_kept(tmp_path, 3 * CHUNK, "interrupted")


def test_the_finished_file_is_synced_beside_the_writer_not_by_it(tmp_path, monkeypatch, good):
    # the per-chunk fdatasync runs on its own thread: the writer does not wait on the disk
    sync, threads = os.fdatasync, []

    def noted(fd):
        threads.append(threading.current_thread().name)
        sync(fd)

    sync_with(monkeypatch, noted)
    code, err = sim(tmp_path / "sim.csv")
    assert code == 0, err
    assert threads and set(threads) == {"recording-sync"}
    assert (tmp_path / "sim.csv").read_bytes() == (tmp_path / "good.csv").read_bytes()


def test_run_with_the_disk_full_is_one_line_and_keeps_what_was_received(tmp_path, monkeypatch):
    # run shares the writer: a failed write stops it with one line, the partial file kept
    write, calls = recording._CsvSink.write, []

    def full_at_the_second(self, cols):
        calls.append(len(cols["t_s"]))
        if len(calls) == 2:
            raise OSError(errno.ENOSPC, "No space left on device")
        write(self, cols)

    monkeypatch.setattr(recording._CsvSink, "write", full_at_the_second)
    code, err = run_cli(["run", "--cycles", "100", "--out", str(tmp_path / "run.csv"), "--json"])
    lines = err.strip().splitlines()
    assert code == 1 and len(lines) == 1 and "No space left on device" in lines[0] and "kept in" in lines[0], err
    kept = read_recording(tmp_path / "run.csv.partial")
    assert kept.meta["complete"] == "false" and len(kept) == calls[0]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run.csv.partial"]
