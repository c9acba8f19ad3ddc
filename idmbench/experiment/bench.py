"""The bench as the CLI and scripts use it: validated run requests, the link, results on disk.

``open_bench()`` opens a port (a device path or a pyserial URL) or, without one, starts the
emulator over a pty and stops it afterwards (the embedded default).
"""

from __future__ import annotations

import dataclasses
import os
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Callable, Iterator

import numpy as np

from idmbench.errors import BenchFault, ConfigError, IdmbenchError, Interrupted, LinkError
from idmbench.experiment.planar_summary import PlanarSummary, reference_channel, summarize_planar, summarize_planar_rest
from idmbench.experiment.planar_summary import rest_indices as planar_rest_indices
from idmbench.experiment.summary import RestSampler, RestSamples, RunSummary, rest_indices, summarize, summarize_rest
from idmbench.model.constants import FS_HZ, V_MAX
from idmbench.model.drive import MAX_FREQ_HZ, WaveSpec
from idmbench.model.planar_drive import PlanarDriveSpec
from idmbench.model.profile import DeviceProfile, ProfileError, StageConfig, load_profile
from idmbench.model.sensor import counts_to_m, encode_words
from idmbench.plotting import check_plot_path, plot_recordings
from idmbench.recording import (LINEAR_EXTRA_COLUMNS, PLANAR_EXTRA_COLUMNS, PlanarRecording, Recording, RecordingWriter,
                                raw_columns, read_recording, write_recording)

if TYPE_CHECKING:  # the link stack is imported where a bench is opened: sim does not need it
    from idmbench.client import BenchClient
    from idmbench.experiment.runner import RunOutcome
    from idmbench.transport.spawn import EmulatorProcess


@dataclass(frozen=True)
class CameraRequest:
    """The planar stage's camera in a run: a frame every ``every_ticks``, exposed ``exposure_ticks``.

    ``out``: the TIFF stack written after the run; ``folder``: where the camera leaves its frames
    (``firmware-sim --camera-dir``; None: a temporary folder for the emulator started by the run).
    """

    every_ticks: int
    exposure_ticks: int
    out: Path
    folder: Path | None = None

    @classmethod
    def from_options(cls, fps: float, profile: DeviceProfile, recording: Path | None, out: str | None,
                     folder: str | None) -> "CameraRequest":
        if not (fps > 0 and fps <= FS_HZ / 2):
            raise ConfigError(f"--camera {fps:g} fps: must be in (0, {FS_HZ // 2}] frames per second")
        every = int(round(FS_HZ / fps))
        exposure_s = profile.camera.exposure_s if profile.camera is not None else 0.01
        exposure = max(1, min(every, int(round(exposure_s * FS_HZ))))
        if out is None:
            if recording is None:
                raise ConfigError("--camera needs --out (the frames go beside the recording) or --camera-out FILE.tif")
            path = recording.with_suffix(".tif")
        else:
            path = Path(out)
        if path.suffix.lower() not in (".tif", ".tiff"):
            raise ConfigError(f"--camera-out {path}: a frame stack is a .tif or .tiff file")
        check_writable(path)
        return cls(every, exposure, path, Path(folder) if folder else None)


@dataclass(frozen=True)
class RunRequest:
    """One run, fully validated: nothing moves until this exists.

    ``spec`` is a WaveSpec (linear bench, setup ``idm`` or ``piezo``) or a PlanarDriveSpec
    (planar stage, setup ``planar``); ``move`` names a planar shortcut (``+y``, ``cw`` ...).
    """

    spec: WaveSpec | PlanarDriveSpec
    setup: str
    device_file: str | None
    profile: DeviceProfile
    out: Path | None
    plot: Path | None
    move: str | None = None
    camera: CameraRequest | None = None

    @property
    def planar(self) -> bool:
        return self.setup == "planar"

    @property
    def total_ticks(self) -> int:
        return self.spec.total_ticks(FS_HZ)

    @classmethod
    def for_planar(cls, spec: PlanarDriveSpec | None, *, device_file, out, plot, max_amp_v: float = V_MAX,
                   max_freq_hz: float = MAX_FREQ_HZ, move: str | None = None, camera_fps: float | None = None,
                   camera_out: str | None = None, camera_dir: str | None = None) -> "RunRequest":
        """Validate a planar run (ranges, host limits, a planar profile, files) before the bench is touched.

        ``spec`` None: a replay (``sim --drive``), whose drive comes from the recording."""
        profile = planar_profile(device_file)
        try:
            if spec is not None:
                spec.validate()
        except ValueError as exc:
            raise ConfigError(str(exc)) from None
        for i, ch in enumerate(spec.channels if spec is not None else (), 1):
            if not ch.enabled:
                continue
            if ch.amp_v > max_amp_v:
                raise ConfigError(f"channel {i}: amplitude {ch.amp_v:g} V above the host safety limit {max_amp_v:g} V (--max-amp)")
            if ch.wave != "table" and ch.freq_hz > max_freq_hz:
                raise ConfigError(f"channel {i}: frequency {ch.freq_hz:g} Hz above the host safety limit {max_freq_hz:g} Hz (--max-freq)")
        out_p = Path(out) if out else None
        if out_p is not None:
            check_writable(out_p)
        plot_p = check_plot_path(plot) if plot else None
        camera = None if camera_fps is None else CameraRequest.from_options(camera_fps, profile, out_p, camera_out, camera_dir)
        return cls(spec, "planar", device_file, profile, out_p, plot_p, move, camera)

    @classmethod
    def from_options(cls, *, wave, amp_v, freq_hz, duty, cycles, hold_s, table_file, setup, device_file, out, plot,
                     max_amp_v: float = V_MAX, max_freq_hz: float = MAX_FREQ_HZ, table: bytes = b"") -> "RunRequest":
        """Validate everything (ranges, host limits, profile, files) before the bench is touched."""
        table = read_table(table_file) if table_file else table
        if wave == "table" and not table:
            raise ConfigError("--wave table needs --table FILE")
        try:
            profile = load_profile(device_file)
        except ProfileError as exc:
            raise ConfigError(str(exc)) from None
        spec = WaveSpec(wave=wave, amp_v=amp_v, freq_hz=freq_hz, duty=duty, cycles=cycles, hold_s=hold_s, table=table)
        try:
            spec.validate()
        except ValueError as exc:
            raise ConfigError(str(exc)) from None
        # the host's own safety limits; the device checks its limits again, independently
        if amp_v > max_amp_v:
            raise ConfigError(f"amplitude {amp_v:g} V above the host safety limit {max_amp_v:g} V (--max-amp)")
        if wave != "table" and freq_hz > max_freq_hz:
            raise ConfigError(f"frequency {freq_hz:g} Hz above the host safety limit {max_freq_hz:g} Hz (--max-freq)")
        out_p = Path(out) if out else None
        if out_p is not None:
            check_writable(out_p)
        plot_p = check_plot_path(plot) if plot else None
        return cls(spec, setup or "idm", device_file, profile, out_p, plot_p)

    def meta(self) -> dict:
        s = self.spec
        if self.planar:
            return planar_meta(s, self.profile, self.move)
        m = {"setup": self.setup, "fs_hz": int(FS_HZ), "optics_n": self.profile.sensor.optics_n, "wave": s.wave,
             "amp_v": s.amp_v, "freq_hz": s.freq_hz, "duty": s.duty, "cycles": s.cycles, "hold_s": s.hold_s}
        if s.wave == "table":
            m["table_ticks"] = len(s.table)
        return m


def load_device_profile(device_file: str | None) -> DeviceProfile:
    """A device profile, its errors as ConfigError (one line naming the table and key)."""
    try:
        return load_profile(device_file)
    except ProfileError as exc:
        raise ConfigError(str(exc)) from None


def planar_profile(device_file: str | None) -> DeviceProfile:
    """The planar device profile of ``device_file``, or the nominal planar stage; refuses a linear one."""
    profile = load_device_profile(device_file)
    if device_file is None:
        return dataclasses.replace(profile, stage=StageConfig("planar"), source="<nominal planar>")
    if not profile.is_planar:
        raise ConfigError(f"device profile {device_file} is a linear bench; --stage planar needs [stage] kind = \"planar\"")
    return profile


def planar_meta(spec: PlanarDriveSpec, profile: DeviceProfile, move: str | None = None) -> dict:
    """Metadata lines of a planar recording: the run, each channel, the laser geometry."""
    g = profile.planar_laser
    m: dict = {"stage": "planar", "fs_hz": int(FS_HZ), "optics_n": profile.sensor.optics_n, "cycles": spec.cycles,
               "hold_s": spec.hold_s, "align_edges": str(bool(spec.align_edges)).lower()}
    if move:
        m["move"] = move
    for i, c in enumerate(spec.channels, 1):
        m[f"ch{i}_wave"] = c.wave
        if c.enabled:
            m.update({f"ch{i}_amp_v": c.amp_v, f"ch{i}_freq_hz": c.freq_hz, f"ch{i}_duty": c.duty, f"ch{i}_phase": c.phase})
            if c.wave == "table":
                m[f"ch{i}_table_ticks"] = len(c.table)
    m.update({"laser_baseline_m": g.baseline_m, "laser_mirror_offset_m": g.mirror_offset_m})
    return m


MOVES_HELP = "+y, -y, 30, 90, 150, 210, 270, 330 (pair directions, deg CCW from +x), cw, ccw (rotation)"


def planar_spec_from_options(*, move: str | None, lag: float, channels: tuple[str, ...], wave: str, amp_v: float,
                             freq_hz: float, duty: float, cycles: int, hold_s: float, raw_phases: bool) -> PlanarDriveSpec:
    """The planar drive of ``run/sim --stage planar``: a named ``move`` and/or ``--ch`` channel specs.

    ``move``: a pair direction or ``cw``/``ccw`` (with ``lag`` cycles between channels); each entry of
    ``channels`` is ``N:off`` or ``N:WAVE[,amp=V][,freq=HZ][,duty=D][,phase=P][,table=FILE]`` and
    replaces channel N (1..3); unset values come from the run's --amp, --freq, --duty.
    """
    from idmbench.model.planar_drive import ChannelSpec, pair_move, rotation

    common = dict(amp_v=amp_v, freq_hz=freq_hz, duty=duty, cycles=cycles, hold_s=hold_s, align_edges=not raw_phases)
    try:
        if move in ("cw", "ccw"):
            spec = rotation(move, lag, **common)
        elif move is not None:
            if lag:
                raise ValueError("--lag is for the rotations cw and ccw")
            spec = pair_move(move, **common)
        else:
            off = ChannelSpec("off", 0.0, freq_hz, duty)
            spec = PlanarDriveSpec((off, off, off), cycles, hold_s, not raw_phases)
    except ValueError as exc:
        raise ConfigError(f"--move {move}: {exc}") from None
    chans = list(spec.channels)
    for text in channels:
        idx, ch = parse_channel_option(text, ChannelSpec(wave, amp_v, freq_hz, duty))
        chans[idx] = ch
    spec = dataclasses.replace(spec, channels=tuple(chans))
    if not any(c.enabled for c in spec.channels):
        raise ConfigError(f"a planar run needs --move ({MOVES_HELP}) or at least one --ch N:WAVE")
    return spec


def parse_channel_option(text: str, default) -> tuple[int, object]:
    """``N:WAVE[,key=value...]`` -> (N - 1, ChannelSpec); ConfigError naming the part that is wrong."""
    from idmbench.model.drive import WAVES

    head, sep, rest = text.partition(":")
    if not sep:
        raise ConfigError(f"--ch {text!r}: expected N:WAVE[,amp=V,freq=HZ,duty=D,phase=P,table=FILE], N = 1..3")
    try:
        n = int(head)
    except ValueError:
        n = 0
    if not 1 <= n <= 3:
        raise ConfigError(f"--ch {text!r}: unknown channel {head!r} (the planar stage has channels 1, 2, 3)")
    parts = [p.strip() for p in rest.split(",") if p.strip()]
    if not parts:
        raise ConfigError(f"--ch {text!r}: no waveform (one of off, {', '.join(WAVES)})")
    wave, values = parts[0].lower(), {}
    if wave not in WAVES + ("off",):
        raise ConfigError(f"--ch {text!r}: unknown wave {parts[0]!r} (one of off, {', '.join(WAVES)})")
    keys = {"amp": "amp_v", "freq": "freq_hz", "duty": "duty", "phase": "phase", "table": "table"}
    for item in parts[1:]:
        key, eq, value = item.partition("=")
        if not eq or key.strip() not in keys:
            raise ConfigError(f"--ch {text!r}: {item!r} is not one of {', '.join(k + '=...' for k in keys)}")
        key = keys[key.strip()]
        if key == "table":
            values[key] = read_table(value.strip())
            continue
        try:
            values[key] = float(value)
        except ValueError:
            raise ConfigError(f"--ch {text!r}: {item!r} is not a number") from None
    if wave == "table" and "table" not in values:
        raise ConfigError(f"--ch {text!r}: a table channel needs table=FILE")
    return n - 1, dataclasses.replace(default, wave=wave, **values)


def read_table(path: str) -> bytes:
    """DA codes from a text file: integers 0..255 separated by commas, spaces or newlines."""
    try:
        text = Path(path).read_text(encoding="utf-8")
    except OSError as exc:
        raise ConfigError(f"cannot read DA table {path}: {exc.strerror or exc}") from None
    except UnicodeDecodeError as exc:
        raise ConfigError(f"DA table {path}: not UTF-8 text (byte {exc.start})") from None
    tokens = [t for t in text.replace(",", " ").split() if not t.startswith("#")]
    try:
        codes = [int(t) for t in tokens]
    except ValueError:
        raise ConfigError(f"DA table {path}: not a list of integers") from None
    if not codes or min(codes) < 0 or max(codes) > 255:
        raise ConfigError(f"DA table {path}: needs 1 or more codes in 0..255")
    return bytes(codes)


def check_writable(path: Path) -> None:
    parent = path.parent if str(path.parent) else Path(".")
    probe = parent
    while not probe.exists() and probe != probe.parent:
        probe = probe.parent
    if not probe.is_dir() or not os.access(probe, os.W_OK):
        raise ConfigError(f"cannot write {path}: {probe} is not a writable folder")
    if path.exists() and path.is_dir():
        raise ConfigError(f"cannot write {path}: it is a folder")


@dataclass
class RunResult:
    """A finished (or faulted) run: summary, faults, where the files went."""

    summary: RunSummary | PlanarSummary
    faults: list[dict]
    out: Path | None
    plot: Path | None
    device: dict = field(default_factory=dict)
    link: dict = field(default_factory=dict)
    complete: bool = True
    camera: dict | None = None

    def as_json(self) -> dict:
        obj = {**self.summary.as_dict(), "faults": self.faults, "out": str(self.out) if self.out else None,
               "plot": str(self.plot) if self.plot else None, "complete": self.complete, "device": self.device,
               "link": self.link}
        if self.camera is not None:
            obj["camera"] = self.camera
        return obj


class Bench:
    """A connected bench (real or emulated)."""

    def __init__(self, client: BenchClient, url: str, emulator: EmulatorProcess | None = None):
        self.client = client
        self.url = url
        self.emulator = emulator

    def device_info(self) -> dict:
        from idmbench.experiment.runner import device_dict

        return device_dict(self.client.info or self.client.hello())

    def run(self, req: RunRequest, progress: Callable[[int, int], None] | None = None) -> RunResult:
        """Run ``req``; the recording is streamed to disk and finalised atomically when complete.

        On a fault the partial recording is kept (``NAME.csv.partial``, ``complete: false``) and
        :class:`BenchFault` is raised with ``.result`` describing what was kept.
        """
        from idmbench.experiment.runner import run_on_bench

        info = self.client.info or self.client.hello()
        check_stage(req, info)
        meta = {**req.meta(), "optics_n": info.optics_n, "source": f"idmbench run ({info.device_name} {info.firmware_version})"}
        extra = PLANAR_EXTRA_COLUMNS if req.planar else LINEAR_EXTRA_COLUMNS
        writer = (RecordingWriter(req.out, meta, extra, fs_hz=info.fs_hz, stage="planar" if req.planar else "linear")
                  if req.out else None)
        cam = req.camera
        arm = (lambda: self.client.configure_camera(cam.every_ticks, cam.exposure_ticks)) if cam else None
        sink = SummaryTee(writer, rest_sampler(req))  # the summary without an array of every position
        try:
            outcome = run_on_bench(self.client, req.spec, req.setup, sink, progress, geometry=req.profile.planar_laser,
                                   before_start=arm)
        except BenchFault as fault:
            outcome = fault.outcome
            kept = writer.abandon(fault.args[0]) if writer else None
            fault.result = self._result(req, outcome, sink, kept, complete=False)
            raise
        except KeyboardInterrupt:
            kept = writer.abandon("interrupted") if writer else None
            where = f"; the {writer.rows} samples received are kept in {kept}" if writer else ""
            frames = self._stack_frames(req, writer.rows if writer else 0, complete=False, wait=False)
            where += f"; {frames['frames']} camera frames in {frames['out']}" if frames and frames["frames"] else ""
            raise Interrupted(f"interrupted: drive set to 0 V{where}") from None
        except BaseException as exc:
            self._stack_frames(req, writer.rows if writer else 0, complete=False, wait=False)
            if writer:
                kept = writer.abandon(str(exc) or type(exc).__name__)
                if isinstance(exc, IdmbenchError):
                    raise type(exc)(f"{exc}; the {writer.rows} samples received are kept in {kept}") from None
            raise
        path = writer.finalize(samples=outcome.samples) if writer else None
        return self._result(req, outcome, sink, path, complete=True)

    def _stack_frames(self, req: RunRequest, n_ticks: int, complete: bool, wait: bool = True) -> dict | None:
        """The camera's frames of the run as one TIFF stack beside the recording (also after a fault).

        The camera renders its frames after their exposure: ``wait`` for those of the ``n_ticks``
        recorded, up to a few seconds a frame."""
        cam = req.camera
        if cam is None or cam.folder is None:
            return None
        from idmbench.camera.beside import expected_frames, stack_frames, wait_for_frames

        if wait:
            want = expected_frames(n_ticks, cam.every_ticks, cam.exposure_ticks)
            wait_for_frames(cam.folder, want, timeout_s=10.0 + 3.0 * want)
        run_meta = {"source": "idmbench run --camera", "recording": str(req.out) if req.out else None,
                    "every_ticks": cam.every_ticks, "exposure_ticks": cam.exposure_ticks, "fs_hz": int(FS_HZ),
                    "complete": complete, "cycles": req.spec.cycles, "move": req.move,
                    "freq_hz": reference_channel(req.spec).freq_hz}
        path, count = stack_frames(cam.folder, cam.out, run_meta)
        return {"frames": count, "out": str(path) if path else None, "every_ticks": cam.every_ticks,
                "exposure_ticks": cam.exposure_ticks}

    def _result(self, req: RunRequest, outcome: RunOutcome, sink: "SummaryTee", path: Path | None,
                complete: bool) -> RunResult:
        summary = summarize_samples(req, sink.sampler.samples())
        plot = None
        if req.plot and path is not None and outcome.samples:
            plot = plot_run(path, req.plot)
        link = {"url": self.url, "requests": self.client.stats.requests, "retransmissions": self.client.stats.retransmissions,
                "framing_errors": self.client.framing_errors}
        camera = self._stack_frames(req, len(outcome.words), complete)
        return RunResult(summary, outcome.faults, path, plot, outcome.device, link, complete, camera)

    def close(self) -> None:
        self.client.transport.close()


class SummaryTee:
    """A run's sink: each chunk to the recording (if any), then its positions to the summary's
    :class:`~idmbench.experiment.summary.RestSampler`."""

    def __init__(self, writer: RecordingWriter | None, sampler: RestSampler):
        self.writer = writer
        self.sampler = sampler

    def append(self, drive_v: np.ndarray, x_m: np.ndarray, **extra: np.ndarray) -> None:
        if self.writer is not None:
            self.writer.append(drive_v, x_m, **extra)
        self.sampler.add(x_m)

    def append_planar(self, drive_v: np.ndarray, pose: np.ndarray, **extra: np.ndarray) -> None:
        if self.writer is not None:
            self.writer.append_planar(drive_v, pose, **extra)
        self.sampler.add(pose)


def check_stage(req: RunRequest, info) -> None:
    """Refuse, before anything moves, a run for the other kind of stage or beyond the device's limits."""
    if req.planar != (info.stage.name == "PLANAR"):
        kind = info.stage.name.lower()
        hint = "use --stage planar" if kind == "planar" else "drop --stage planar"
        raise ConfigError(f"the device is a {kind} stage ({info.device_name}); {hint}; nothing was started")
    chans = [c for c in req.spec.channels if c.enabled] if req.planar else [req.spec]
    for c in chans:
        if c.amp_v > info.max_amp_v or (c.wave != "table" and c.freq_hz > info.max_freq_hz):
            raise ConfigError(f"the device allows at most {info.max_amp_v:g} V and {info.max_freq_hz:g} Hz "
                              f"(asked {c.amp_v:g} V, {c.freq_hz:g} Hz); nothing was started")


def summarize_run(req: RunRequest, positions: np.ndarray) -> RunSummary | PlanarSummary:
    """The run's summary from its positions (linear (n,), planar (n, 3) poses)."""
    if req.planar:
        return summarize_planar(positions, req.spec, FS_HZ)
    return summarize(positions, req.spec, FS_HZ)


def rest_sampler(req: RunRequest) -> RestSampler:
    """What the run's summary reads, gathered as its positions stream by (O(cycles) memory)."""
    if req.planar:
        return RestSampler(planar_rest_indices(req.spec, req.total_ticks, FS_HZ), (3,))
    return RestSampler(rest_indices(req.spec, req.total_ticks, FS_HZ))


def summarize_samples(req: RunRequest, samples: RestSamples) -> RunSummary | PlanarSummary:
    """:func:`summarize_run` from the samples a :func:`rest_sampler` gathered."""
    if req.planar:
        return summarize_planar_rest(samples, req.spec, FS_HZ)
    return summarize_rest(samples, req.spec, FS_HZ)


def plot_run(path: Path, plot: Path) -> Path:
    rec = read_recording(path, stage=None)
    if rec.stage == "planar":
        from idmbench.plotting import plot_planar

        return plot_planar([rec], plot)
    return plot_recordings([rec], plot)


@contextmanager
def open_bench(port: str | None = None, device_file: str | None = None, realtime: bool = False,
               stall_s: float = 1.0, link: str = "serial", can_interface: str | None = None, channel: str | None = None,
               bitrate: int | None = None, fd: bool | None = None, data_bitrate: int | None = None,
               stage: str | None = None, camera_dir: str | os.PathLike | None = None) -> Iterator[Bench]:
    """Connect to ``port``, or start the emulator (with ``device_file``) and connect to it.

    ``stage="planar"`` without a device file starts the emulator as the nominal planar stage;
    ``camera_dir`` attaches its camera, writing frames there.

    ``link="can"``: over python-can instead (``can_interface``, ``channel``, ``bitrate`` and
    ``data_bitrate`` in bit/s, ``fd``; what is not given comes from python-can's configuration,
    see :func:`idmbench.transport.can_link.resolve_settings`). Without a channel the emulator is
    started as an SLCAN adapter (``--can slcan-pty``) and python-can's ``slcan`` talks to it.
    """
    from idmbench.client import BenchClient
    from idmbench.transport.serial_link import SerialTransport
    from idmbench.transport.spawn import EmulatorProcess

    emulator = None
    emu_args = (["--device", str(device_file)] if device_file else (["--stage", stage] if stage else []))
    emu_args += ["--realtime"] if realtime else []
    emu_args += ["--camera-dir", str(camera_dir)] if camera_dir is not None else []
    if link == "can":
        from idmbench.transport.can_link import CanTransport, resolve_settings  # python-can costs ~55 ms to import

        if port is not None:
            raise ConfigError("--port is for --link serial; a CAN link takes --channel (and --can-interface)")
        settings = resolve_settings(can_interface, channel, bitrate, fd, data_bitrate)
        if settings.channel is None:
            if settings.interface != "slcan":
                raise ConfigError(f"CAN interface {settings.interface} needs --channel (only the emulator's slcan starts without one)")
            emulator = EmulatorProcess(["--can", "slcan-pty"] + emu_args)
            settings = dataclasses.replace(settings, channel=emulator.url)
        url = settings.describe()
        connect = lambda: CanTransport.open(settings)  # noqa: E731
    elif link != "serial":
        raise ConfigError(f"link {link!r}: expected serial or can")
    elif any(v is not None for v in (can_interface, channel, bitrate, fd, data_bitrate)):
        raise ConfigError("--can-interface, --channel, --bitrate, --fd and --data-bitrate need --link can")
    elif port is None:
        emulator = EmulatorProcess(["--serial", "pty"] + emu_args)
        url = emulator.url
    else:
        url = port
        if "://" not in url and not os.path.exists(url):
            raise ConfigError(f"port {url}: no such device")
    if link == "serial":
        connect = lambda: SerialTransport(url)  # noqa: E731
    try:
        transport = connect()
    except BaseException:
        if emulator:
            emulator.stop()
        raise
    client = BenchClient(transport, stall_s=stall_s)
    bench = Bench(client, url, emulator)
    try:
        client.hello()
        yield bench
    except LinkError as exc:
        if emulator is not None and not emulator.alive:
            tail = emulator.stderr_tail()
            raise type(exc)(f"{exc} (emulator exited with code {emulator.proc.returncode}{': ' + tail if tail else ''})") from None
        raise
    finally:
        bench.close()
        if emulator:
            emulator.stop()


def simulate_request(req: RunRequest, drive_file: str | None = None, setup_override: str | None = None) -> RunResult:
    """``idmbench sim``: the host's own model of the bench, same recording as the emulator's."""
    if req.planar:
        return simulate_planar_request(req, drive_file)
    # imported here: the model pulls in numba, which `run` on a real port does not need
    from idmbench.experiment.simulate import run_in_stages, simulate_drive

    if drive_file:
        src = read_recording(drive_file)
        if abs(src.fs_hz - FS_HZ) > 1e-6:
            raise ConfigError(f"{drive_file}: fs_hz {src.fs_hz:g}, the model runs at {FS_HZ} Hz")
        rec = simulate_drive(req.profile, src, setup=setup_override)
        path = write_recording(req.out, rec) if req.out else None
        summary = summarize(rec.x_m, _replay_spec(src, len(rec)), FS_HZ)
    else:
        n = req.profile.sensor.optics_n
        samples, path = _stream_simulation(req, *run_in_stages(req.profile, req.spec, req.setup),
                                           lambda counts: counts_to_m(counts, n))
        summary = summarize_samples(req, samples)
    plot = plot_recordings([read_recording(path)], req.plot) if (req.plot and path) else None
    return RunResult(summary, [], path, plot, {"name": "host model"}, {})


def simulate_planar_request(req: RunRequest, drive_file: str | None = None) -> RunResult:
    """``idmbench sim --stage planar``: the host's planar model, the emulator's recording bit for bit;
    ``drive_file``: replay the three drive columns of a planar recording (any source)."""
    from idmbench.experiment.simulate import planar_run_in_stages, simulate_planar_drive
    from idmbench.model.planar_sensor import counts_to_pose

    if drive_file:
        src = read_recording(drive_file, stage="planar")
        if abs(src.fs_hz - FS_HZ) > 1e-6:
            raise ConfigError(f"{drive_file}: fs_hz {src.fs_hz:g}, the model runs at {FS_HZ} Hz")
        rec = simulate_planar_drive(req.profile, src)
        spec = replay_planar_spec(src)
        path = write_recording(req.out, rec) if req.out else None
        summary = summarize_planar(rec.pose, spec, FS_HZ)
    else:
        g, n = req.profile.planar_laser, req.profile.sensor.optics_n
        samples, path = _stream_simulation(req, *planar_run_in_stages(req.profile, req.spec),
                                           lambda counts: counts_to_pose(counts, g, n))
        summary = summarize_samples(req, samples)
    plot = plot_run(path, req.plot) if (req.plot and path) else None
    return RunResult(summary, [], path, plot, {"name": "host model", "stage": "planar"}, {})


def _stream_simulation(req: RunRequest, moves, sense: Callable[[np.ndarray], np.ndarray],
                       positions: Callable[[np.ndarray], np.ndarray]) -> tuple[RestSamples, Path | None]:
    """A simulation's chunks into the request's recording, as a run streams. ``moves``: chunks of
    (DA codes, volts, the plant's output), made on the main thread (drive chain and plant, the
    sequential part); each chunk's laser counts (``sense``, in order), positions (``positions``
    of the counts), summary samples, laser words and CSV rows are made and written on a worker
    thread meanwhile (the plant and the formatter release the GIL); memory bounded by the
    chunk. Returns what the summary reads of the positions (m; planar poses) and the
    recording's path (None without ``req.out``).

    On an error (the writer's included) or Ctrl-C every chunk already made is written before
    the partial recording is kept (``complete: false``), as a run keeps what it received."""
    from idmbench.experiment.pipeline import InOrder

    meta = {**req.meta(), "source": "idmbench sim (host model)"}
    stage = "planar" if req.planar else "linear"
    writer = (RecordingWriter(req.out, meta, PLANAR_EXTRA_COLUMNS if req.planar else LINEAR_EXTRA_COLUMNS,
                              fs_hz=float(meta["fs_hz"]), stage=stage, final_meta_known=True) if req.out else None)
    sampler = rest_sampler(req)
    append = None if writer is None else (writer.append_planar if req.planar else writer.append)

    def record(codes: np.ndarray, volts: np.ndarray, moved: np.ndarray) -> None:
        counts = sense(moved)
        pos = positions(counts)
        sampler.add(pos)
        if append is not None:
            append(volts, pos, **raw_columns(encode_words(counts), codes))

    worker = InOrder(record, name="recording-writer")
    try:
        for chunk in moves:
            worker.put(*chunk)
        worker.close()
    except BaseException as exc:
        try:
            worker.close()
        except BaseException:
            pass  # the first error is the one to report
        finally:
            if hasattr(moves, "close"):
                moves.close()  # stops the thread making the drives ahead now, not when collected
        if writer is None:
            raise
        interrupted = isinstance(exc, KeyboardInterrupt)
        kept = writer.abandon("interrupted" if interrupted else (str(exc) or type(exc).__name__))
        where = f"; the {writer.rows} rows made are kept in {kept}"
        if interrupted:
            raise Interrupted(f"interrupted{where}") from None
        if isinstance(exc, IdmbenchError):
            raise type(exc)(f"{exc}{where}") from None
        raise
    return sampler.samples(), (writer.finalize() if writer else None)


def replay_planar_spec(src: PlanarRecording) -> PlanarDriveSpec:
    """The replayed planar run's spec from its metadata (for the per-cycle summary), else one cycle
    as long as the recording."""
    from idmbench.model.planar_drive import ChannelSpec

    m = src.meta
    try:
        chans = []
        for i in (1, 2, 3):
            wave = m.get(f"ch{i}_wave", "off")
            if wave == "off":
                chans.append(ChannelSpec("off"))
                continue
            chans.append(ChannelSpec(wave, float(m[f"ch{i}_amp_v"]), float(m[f"ch{i}_freq_hz"]), float(m[f"ch{i}_duty"]),
                                     float(m.get(f"ch{i}_phase", 0.0)), table=bytes(int(m.get(f"ch{i}_table_ticks", 0)))))
        return PlanarDriveSpec(tuple(chans), int(float(m["cycles"])), float(m.get("hold_s", 0.0)),
                               m.get("align_edges", "true") == "true").validate()
    except (KeyError, ValueError):
        off = ChannelSpec("off")
        return PlanarDriveSpec((ChannelSpec("table", table=bytes(max(1, len(src)))), off, off), cycles=1)


def _replay_spec(src: Recording, n: int) -> WaveSpec:
    """The replayed run's spec from its metadata (for the per-cycle summary), else one cycle."""
    try:
        spec = WaveSpec(wave=src.meta.get("wave", "sawtooth"), amp_v=float(src.meta.get("amp_v", 0)),
                        freq_hz=float(src.meta["freq_hz"]), duty=float(src.meta.get("duty", 0.5)),
                        cycles=int(float(src.meta["cycles"])))
        if spec.wave != "table":
            return spec
    except (KeyError, ValueError):
        pass
    return WaveSpec(wave="table", cycles=1, table=bytes(max(1, n)))
