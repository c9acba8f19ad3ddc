"""Which stage a set of recordings is, and reading planar ones (light: only the recording module,
so ``idmbench diagnose`` can pick the stage before importing a diagnosis)."""

from __future__ import annotations


def recording_files(paths) -> list:
    """The recording files named by ``paths`` (a folder: its *.csv and *.h5, sorted)."""
    from pathlib import Path

    from idmbench.errors import RecordingError
    from idmbench.recording import HDF5_SUFFIXES

    files = []
    for p in map(Path, paths):
        if p.is_dir():
            found = sorted(f for f in p.iterdir() if f.suffix.lower() in (".csv", *HDF5_SUFFIXES) and f.is_file())
            if not found:
                raise RecordingError(f"{p}: no recordings (*.csv) in this folder, nor HDF5 ones (*.h5)")
            files.extend(found)
        elif p.exists():
            files.append(p)
        else:
            raise RecordingError(f"{p}: no such file or folder")
    return files


def stage_of_paths(paths) -> str:
    """``planar`` when every recording named by ``paths`` is planar, ``linear`` when none is;
    RecordingError (one line) for a mixture."""
    from idmbench.errors import RecordingError
    from idmbench.recording import peek_stage

    stages = {f: peek_stage(f) for f in recording_files(paths)}
    kinds = set(stages.values())
    if len(kinds) > 1:
        planar = [f.name for f, s in stages.items() if s == "planar"][:3]
        raise RecordingError(f"planar and linear recordings mixed ({', '.join(planar)} ... are planar): "
                             "diagnose one stage at a time")
    return kinds.pop() if kinds else "linear"


def read_planar_recordings(paths) -> list:
    """Planar recordings from files and folders, names made unique."""
    from idmbench.recording import read_recording

    recs = [read_recording(f, stage="planar") for f in recording_files(paths)]
    names = [r.name for r in recs]
    for i, r in enumerate(recs):
        if names.count(r.name) > 1:
            r.name = f"{r.name}#{i}"
    return recs
