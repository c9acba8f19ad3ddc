"""The API's functions that need no open bench: the model, recordings, identification, diagnosis,
camera tracking, balancing on the model. Each is the code path of its CLI command."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any, Sequence

from idmbench.api.progress import Progress
from idmbench.api.results import (
    BalanceResult,
    DiagnoseResult,
    IdentifyResult,
    RunResult,
    TrackResult,
)
from idmbench.errors import CameraError, ConfigError, TrackingError

SIM_KEYWORDS = ("wave", "amp", "freq", "duty", "cycles", "hold", "table", "setup", "device", "out", "plot",
                "max_amp", "max_freq", "stage", "move", "lag", "ch", "raw_phases", "drive")
"""What :func:`sim` takes: ``idmbench sim``'s options without their dashes."""


def sim(**options: Any) -> RunResult:
    """The same run on the host's own model of the bench (no link): ``idmbench sim``.

    Takes :meth:`idmbench.Bench.run`'s keywords, plus ``device`` (the profile TOML of the bench
    modelled; default the nominal one) and ``drive`` (replay the drive column(s) of this
    recording through the model). The recording is the emulator's for the same run, bit for bit.
    """
    from idmbench.experiment.bench import simulate_request
    from idmbench.experiment.options import from_keywords, request_from_options

    kw = from_keywords(options, SIM_KEYWORDS, "idmbench.sim")
    req = request_from_options(kw, "sim")
    result = simulate_request(req, drive_file=kw["drive_file"], setup_override=kw["setup"])
    return RunResult(result.as_json(), result)


def read_recording(path: str | os.PathLike, stage: str | None = None):
    """A recording CSV (docs/recording-format.md; any tool's) as numpy columns and its metadata.

    Returns a :class:`~idmbench.recording.Recording` (linear: ``t_s`` s, ``drive_v`` V, ``x_m`` m,
    ``extra`` columns, ``meta`` dict) or a :class:`~idmbench.recording.PlanarRecording` (``drive_v``
    (n, 3) V, ``pose`` (n, 3): x_m, y_m, theta_rad), each with ``.to_pandas()``. ``stage``:
    ``linear`` or ``planar`` to refuse the other kind; None reads either. RecordingError otherwise.
    """
    from idmbench.recording import read_recording as _read

    return _read(path, stage=stage)


def _recordings(items) -> list:
    """Paths, folders and Recording objects -> Recordings (names made unique, as read_recordings does)."""
    from idmbench.recording import PlanarRecording, Recording, read_recordings

    if isinstance(items, (str, os.PathLike, Recording, PlanarRecording)):
        items = [items]
    recs = []
    for it in items:
        recs.extend([it] if isinstance(it, (Recording, PlanarRecording)) else read_recordings([it]))
    names = [r.name for r in recs]
    for i, r in enumerate(recs):
        if names.count(r.name) > 1:
            r.name = f"{r.name}#{i}"
    return recs


def identify(recordings, *, model: str | os.PathLike | None = None, out: str | os.PathLike | None = None) -> IdentifyResult:
    """k (N/m), c (N s/m), d (m/V) from piezo-rig recordings and mu from IDM recordings: ``idmbench identify``.

    recordings : paths of CSV files or folders of them, Recording objects, or a mix
    model : model file / device profile ([plant]): M, m, g, the amplifier corner, and k, c, d when
        no piezo recordings are given (default the nominal bench)
    out : also write the identified model (TOML) there

    To run the identification experiments first, use :meth:`idmbench.Bench.identify`.
    Raises IdentificationError when the recordings cannot determine the parameters.
    """
    return _identify(recordings, model, out, saved=None)


def _identify(recordings, model, out, saved) -> IdentifyResult:
    from idmbench.experiment.bench import check_writable
    from idmbench.ident import identify as run_identify
    from idmbench.ident import load_model, write_model
    from idmbench.ident.modelfile import model_effects

    model_file = os.fspath(model) if model is not None else None
    params = load_model(model_file)
    ignored = model_effects(model_file)
    if out is not None:
        check_writable(Path(out))
    recs = _recordings(recordings)
    result = run_identify(recs, params)
    if ignored:
        result.warnings.append(f"the model file's effects ({', '.join(ignored)}) are not used: identify fits "
                               f"the nominal model (M, m, g, amp_cutoff_hz and unidentified k, c, d come from it)")
    model_path = write_model(os.fspath(out), result, [r.name for r in recs]) if out is not None else None
    obj = result.as_json()
    obj["saved"] = str(saved) if saved else None
    obj["model_file"] = str(model_path) if model_path else None
    return IdentifyResult(obj, result)


def diagnose(recordings, *, model: str | os.PathLike | None = None, report: str | os.PathLike | None = None,
             progress=None) -> DiagnoseResult:
    """Where and why the model and the recordings disagree, and which missing physics explains it:
    ``idmbench diagnose``.

    recordings : paths, folders, Recording objects; model : model file / device profile (fixed
    M, m, g, amplifier; the start for k, c, d, mu); report : also write plots and a Markdown
    report into this folder; progress : see :mod:`idmbench.api.progress` (steps of the procedure).
    """
    from idmbench.diagnose.engine import diagnose as run_diagnosis
    from idmbench.ident.modelfile import load_model

    params = load_model(os.fspath(model) if model is not None else None)
    recs = _recordings(recordings)
    with Progress(progress, "diagnosing") as prog:
        d = run_diagnosis(recs, params, progress=prog.steps())
    obj = d.as_json()
    if report is not None:
        from idmbench.diagnose.report import write_report

        obj["report"] = str(write_report(d, report))
    return DiagnoseResult(obj, d)


def track(frames: str | os.PathLike | Sequence, *, pixel_size_um: float | None = None,
          centre_px: tuple[float, float] | None = None, out: str | os.PathLike | None = None,
          plot: str | os.PathLike | None = None, laser: str | os.PathLike | None = None, progress=None) -> TrackResult:
    """The plate's x, y, theta in camera frames, sub-pixel: ``idmbench track``.

    frames : a multi-page TIFF, a folder of TIFF/PNG frames (sorted by name), or a sequence of 2-D
        arrays (then ``pixel_size_um`` is needed)
    pixel_size_um : object-space pixel size, um (default: the frames' metadata)
    centre_px : the tracked point in the first frame, (column, row) pixels (default the centre)
    out : also write the poses CSV; plot : also write the plot (.png/.svg/.pdf)
    laser : the planar recording taken beside the frames (``run --camera``): the result gets
        ``laser`` (camera minus laser per frame: rms_m, rms_theta_rad, worst_in_se) and the plot
        the laser's x, y, theta overlaid

    Per frame: displacement of the tracked point and rotation about it relative to the first frame
    (x right, y up the image, theta counter-clockwise). Frames that could not be tracked are listed
    in ``failed`` (``idmbench track`` exits 1 then; this returns the result).
    """
    from idmbench.camera.poses import compare_with_laser, laser_at_frames, plot_poses, pose_rows, summary, write_poses_csv
    from idmbench.camera.tiff import FrameStack, read_frames
    from idmbench.camera.track import Tracker

    if plot is not None:
        from idmbench.plotting import check_plot_path

        check_plot_path(plot)
    if pixel_size_um is not None and not pixel_size_um > 0:
        raise ConfigError(f"pixel_size_um: must be > 0, got {pixel_size_um}")
    laser_rec = None
    if laser is not None:
        from idmbench.recording import read_recording as _read

        laser_rec = _read(laser, stage="planar")
    if isinstance(frames, (str, os.PathLike)):
        stack = read_frames(frames)
        label = os.fspath(frames)
    else:
        images = list(frames)
        stack = FrameStack(images, [{} for _ in images], {}, "arrays", [f"frame {i}" for i in range(len(images))])
        label = "frames"
    if len(stack) == 0:
        raise CameraError(f"{label}: no frames")
    px = pixel_size_um * 1e-6 if pixel_size_um is not None else stack.pixel_size_m
    if px is None:
        raise CameraError(f"{label}: pixel size unknown (the frames carry none): give pixel_size_um")
    shape0 = stack.images[0].shape
    for i, img in enumerate(stack.images):
        if img.ndim not in (2, 3) or img.shape[:2] != shape0[:2]:
            raise CameraError(f"{stack.names[i]}: frame size {img.shape[1::-1]} differs from the first frame's "
                              f"{shape0[1::-1]} (mixed sizes)")
    if centre_px is not None:
        centre_px = (float(centre_px[0]), float(centre_px[1]))
        if not (0 <= centre_px[0] <= shape0[1] - 1 and 0 <= centre_px[1] <= shape0[0] - 1):
            raise ConfigError(f"centre_px: {centre_px} is outside the {shape0[1]} x {shape0[0]} frame")
    try:
        tracker = Tracker(stack.images[0], centre_px=centre_px)
    except TrackingError as exc:
        raise TrackingError(f"{stack.names[0]}: {exc}".replace("frame 0: ", "")) from None
    poses = []
    with Progress(progress, "tracking") as prog:
        for i, img in enumerate(stack.images):
            poses.append(tracker.track(img))
            prog.update(i + 1, len(stack))
    rows = pose_rows(poses, px, [m.get("t_s") for m in stack.frame_meta])
    cycles, freq = stack.run_meta.get("cycles"), stack.run_meta.get("freq_hz")
    summ = summary(rows, stack.names, float(cycles) if cycles else None, px, float(freq) if freq else None)
    laser_poses = None
    if laser_rec is not None:
        if any("tick" not in m for m in stack.frame_meta):
            raise CameraError(f"{label}: laser= needs frames with tick metadata (frames of idmbench run --camera)")
        laser_poses = laser_at_frames(laser_rec, stack.frame_meta)
        summ["laser"] = compare_with_laser(rows, laser_poses)
    if out is not None:
        meta = {"source": "idmbench track", "frames_source": stack.source, "pixel_size_m": px,
                "centre_px": "%g,%g" % tracker.centre, "frames": len(rows), "failed": len(summ["failed"]),
                "convention": "x right, y up the image, theta counter-clockwise; pose of the tracked point relative to frame 0"}
        if cycles:
            meta["cycles"] = cycles
        write_poses_csv(out, rows, meta)
    if plot is not None:
        plot_poses(rows, plot, laser=laser_poses)
    result = TrackResult(summ, poses, rows)
    result.laser_poses = laser_poses
    return result


def balance(direction: float | str, *, amp: float = 100.0, freq: float = 300.0, duty: float = 0.95, cycles: int = 16,
            verify_cycles: int = 100, device: str | os.PathLike | None = None, out: str | os.PathLike | None = None,
            progress=None) -> BalanceResult:
    """``idmbench balance --model``: the channel voltages (V) that move the planar stage along
    ``direction`` (deg CCW from +x, or ``+x``, ``-x``, ``+y``, ``-y``) without rotating it, found
    and verified on the host model of ``device`` (a planar profile; default the nominal stage).
    On a bench: :meth:`idmbench.Bench.balance`."""
    return _balance(direction, amp, freq, duty, cycles, verify_cycles, os.fspath(device) if device else None, out,
                    bench=None, progress=progress)


def _balance(direction, amp, freq, duty, cycles, verify_cycles, device_file, out, bench, progress) -> BalanceResult:
    from idmbench.experiment.balance import balance as solve
    from idmbench.experiment.balance import signed_spec
    from idmbench.experiment.bench import RunRequest, planar_profile, simulate_request
    from idmbench.experiment.options import parse_direction

    angle = parse_direction(direction)
    if not (0 < amp <= 100 and 0 < freq <= 5000 and 0.5 < duty < 1):
        raise ConfigError("amp must be in (0, 100] V, freq in (0, 5000] Hz, duty in (0.5, 1) (the forward duty)")
    if not (4 <= int(cycles) <= 2000 and 2 <= int(verify_cycles) <= 100000):
        raise ConfigError("cycles must be in [4, 2000], verify_cycles in [2, 100000]")
    profile = planar_profile(device_file)
    out_file = os.fspath(out) if out is not None else None

    def request(spec, path=None):
        return RunRequest.for_planar(spec, device_file=device_file, out=path, plot=None)

    def verify_spec(result):
        return signed_spec(result.amps_v, freq_hz=freq, duty=duty, cycles=verify_cycles, hold_s=0.005)

    with Progress(progress, "balancing") as prog:
        calls = {"n": 0}

        def counted(evaluate):
            def run(spec):
                calls["n"] += 1
                prog.update(calls["n"], 0, f"balancing: trial run {calls['n']}")
                return evaluate(spec)
            return run

        if bench is None:
            from idmbench.experiment.planar_summary import summarize_planar
            from idmbench.experiment.simulate import simulate_planar_run
            from idmbench.model.constants import FS_HZ

            def evaluate(spec):
                return summarize_planar(simulate_planar_run(profile, spec)[2], spec, FS_HZ).step_mean

            result = solve(counted(evaluate), profile.planar, angle, max_amp_v=amp, freq_hz=freq, duty=duty, cycles=cycles)
            verified = simulate_request(request(verify_spec(result), out_file))
        else:
            inner = bench.raw
            result = solve(counted(lambda spec: inner.run(request(spec)).summary.step_mean), profile.planar, angle,
                           max_amp_v=amp, freq_hz=freq, duty=duty, cycles=cycles)
            verified = inner.run(request(verify_spec(result), out_file))
    obj = {**result.as_dict(), "verified": verified.as_json(), "on": "model" if bench is None else "bench"}
    return BalanceResult(obj, result)
