"""``idmbench run``, ``sim`` and ``info``: drive the bench (or its model) and summarise."""

from __future__ import annotations

import contextlib
import dataclasses
import functools
import platform
import tempfile
from pathlib import Path

import click

from idmbench import __version__
from idmbench.cli import output
from idmbench.errors import BenchFault
from idmbench.experiment.bench import (
    MOVES_HELP,
    RunRequest,
    open_bench,
    simulate_request,
)
from idmbench.model.drive import WAVES
from idmbench.model.params import SETUPS


def wave_options(f):
    """Options shared by every command that drives the bench."""
    opts = [
        click.option("--wave", type=click.Choice(WAVES), default="sawtooth", show_default=True, help="Waveform generated on the device."),
        click.option("--amp", "amp_v", type=float, default=100.0, show_default=True, help="Amplitude at the piezo, V (0..100)."),
        click.option("--freq", "freq_hz", type=float, default=300.0, show_default=True, help="Frequency, Hz (<= 5000)."),
        click.option("--duty", type=float, default=0.95, show_default=True, help="Rise fraction of the period (0.95 forward, 0.05 backward)."),
        click.option("--cycles", type=int, default=40, show_default=True, help="Number of periods."),
        click.option("--hold", "hold_s", type=float, default=0.005, show_default=True, help="Time at 0 V after the cycles, s."),
        click.option("--table", "table_file", type=click.Path(dir_okay=False), default=None, help="DA codes (0..255, one per tick) for --wave table."),
        click.option("--setup", type=click.Choice(SETUPS), default=None, help="idm (default): slider measured; piezo: identification rig."),
        click.option("--device", "device_file", type=click.Path(dir_okay=False), default=None, help="Device profile TOML (emulator / model)."),
        click.option("--out", "out_file", type=click.Path(dir_okay=False), default=None, help="Recording CSV (default: runs/<time>-<wave>.csv)."),
        click.option("--plot", "plot_file", type=click.Path(dir_okay=False), default=None, help="Also write the time-position graph (.png/.svg/.pdf)."),
        click.option("--json", "as_json", is_flag=True, help="Print one JSON object instead of the table."),
        click.option("--max-amp", "max_amp_v", type=float, default=100.0, show_default=True, help="Host safety limit on the amplitude, V."),
        click.option("--max-freq", "max_freq_hz", type=float, default=5000.0, show_default=True, help="Host safety limit on the frequency, Hz."),
        # the planar stage (docs/planar.md)
        click.option("--stage", type=click.Choice(["linear", "planar"]), default=None,
                     help="linear: the 1-D bench; planar: the three-actuator x-y-theta stage (default: the device profile's)."),
        click.option("--move", default=None, metavar="DIR", help=f"Planar: {MOVES_HELP}."),
        click.option("--lag", type=float, default=0.0, show_default=True, help="Planar rotation: phase lag between channels, cycles [0, 1)."),
        click.option("--ch", "channels", multiple=True, metavar="N:WAVE[,amp=V,freq=HZ,duty=D,phase=P,table=FILE]",
                     help="Planar: channel N's waveform (repeatable; replaces what --move set; N:off for 0 V)."),
        click.option("--raw-phases", is_flag=True, help="Planar: do not align backward sawtooths' fast edges with the forward ones."),
    ]
    for o in reversed(opts):
        f = o(f)
    return f


LINK_KEYS = ("link", "can_interface", "channel", "bitrate", "data_bitrate", "fd")


def link_options(f):
    """Link selection for a command that talks to the bench: ``--link serial|can`` and the CAN settings.

    The command gets them as one ``link`` dict to pass on: ``open_bench(port=port, ..., **link)``.
    CAN settings not given here come from python-can's configuration (CAN_INTERFACE,
    CAN_CHANNEL, CAN_BITRATE, CAN_CONFIG, ~/.canrc).
    """
    opts = [
        click.option("--link", type=click.Choice(["serial", "can"]), default="serial", show_default=True,
                     help="serial: --port (a pty, UART or pyserial URL); can: python-can, see --can-interface / --channel."),
        click.option("--can-interface", default=None, metavar="NAME",
                     help="python-can interface: slcan, socketcan, pcan, kvaser, ... (default: CAN_INTERFACE, else slcan)."),
        click.option("--channel", default=None, metavar="CH",
                     help="CAN channel: can0, /dev/ttyACM0, PCAN_USBBUS1 ... (default: CAN_CHANNEL; none: start the emulator as an SLCAN adapter)."),
        click.option("--bitrate", type=click.IntRange(min=1), default=None, metavar="B",
                     help="CAN nominal bit rate, bit/s (default: CAN_BITRATE, else 500000)."),
        click.option("--data-bitrate", type=click.IntRange(min=1), default=None, metavar="B",
                     help="CAN FD data-phase bit rate, bit/s (default 2000000)."),
        click.option("--fd", is_flag=True, default=None, help="CAN FD: 64-byte frames with bit rate switch."),
    ]

    @functools.wraps(f)
    def wrapper(*args, **kw):
        return f(*args, link={k: kw.pop(k) for k in LINK_KEYS}, **kw)

    for o in reversed(opts):
        wrapper = o(wrapper)
    return wrapper


def _stage(kw: dict) -> str:
    """The stage of the run: --stage, else the replayed recording's or the device profile's, else linear."""
    from idmbench.experiment.options import run_stage

    return run_stage(kw)


def _request(kw: dict, command: str) -> RunRequest:
    """The validated request of the command's options: the code path of the Python API's run and sim."""
    from idmbench.experiment.options import request_from_options

    return request_from_options(kw, command)


def default_out_path(wave: str, command: str) -> str:
    from idmbench.experiment.options import default_out_path as path

    return path(wave, command)


@click.command()
@wave_options
@click.option("--port", default=None, help="Device port: a path (/dev/ttyUSB0) or a pyserial URL (socket://host:port). Default: start the emulator.")
@click.option("--realtime", is_flag=True, help="Auto-started emulator paces ticks to the wall clock.")
@click.option("--camera", "camera_fps", type=float, default=None, metavar="FPS",
              help="Planar: record camera frames at FPS beside the laser (a TIFF stack beside --out).")
@click.option("--camera-out", type=click.Path(dir_okay=False), default=None, help="Planar: the camera's TIFF stack (default: --out with .tif).")
@click.option("--camera-dir", type=click.Path(file_okay=False), default=None,
              help="Planar, with --port: the folder the camera leaves its frames in (firmware-sim --camera-dir).")
@link_options
def run(port, realtime, camera_fps, camera_out, camera_dir, link, **kw):
    """Run a waveform on the bench and record the laser position."""
    from idmbench.experiment.options import check_camera_options

    check_camera_options({**kw, "camera_fps": camera_fps, "camera_out": camera_out, "camera_dir": camera_dir}, port)
    kw = {**kw, "camera_fps": camera_fps, "camera_out": camera_out, "camera_dir": camera_dir}
    req = _request(kw, "run")  # everything is validated before the bench is touched
    with contextlib.ExitStack() as stack:
        if req.camera is not None and req.camera.folder is None:  # the emulator started here gets a camera
            folder = Path(stack.enter_context(tempfile.TemporaryDirectory(prefix="idmbench-camera-")))
            req = dataclasses.replace(req, camera=dataclasses.replace(req.camera, folder=folder))
        _run(req, port, realtime, link, kw["as_json"])


def _run(req: RunRequest, port, realtime: bool, link: dict, as_json: bool) -> None:
    emulator_camera = req.camera.folder if (req.camera is not None and port is None) else None
    with output.progress(enabled=not as_json) as prog:
        task = prog.add_task("running", total=req.total_ticks)
        with open_bench(port=port, device_file=req.device_file, realtime=realtime, stage="planar" if req.planar else None,
                        camera_dir=emulator_camera, **link) as bench:
            try:
                result = bench.run(req, progress=lambda done, total: prog.update(task, completed=done, total=total))
            except BenchFault as fault:
                _report(fault.result, as_json, title="run (faulted)")
                raise
    _report(result, as_json, title="run")


@click.command()
@wave_options
@click.option("--drive", "drive_file", type=click.Path(dir_okay=False), default=None, help="Replay the drive_v column of this recording through the model.")
def sim(drive_file, **kw):
    """The same run on the host's own model of the bench (no link)."""
    req = _request({**kw, "drive_file": drive_file}, "sim")
    result = simulate_request(req, drive_file=drive_file, setup_override=kw["setup"])
    _report(result, kw["as_json"], title="sim")


@click.command()
@click.option("--port", default=None, help="Device port or pyserial URL. Default: start the emulator.")
@click.option("--json", "as_json", is_flag=True)
@link_options
def info(port, as_json, link):
    """Versions and the device's HELLO (for bug reports)."""
    import can
    import numba
    import numpy
    import serial

    with open_bench(port=port, **link) as bench:
        dev = bench.device_info()
    obj = {"idmbench": __version__, "python": platform.python_version(), "platform": platform.platform(),
           "numpy": numpy.__version__, "numba": numba.__version__, "pyserial": serial.VERSION, "python-can": can.__version__,
           "port": bench.url, "device": dev}
    if as_json:
        output.print_json(obj)
        return
    rows = [(k, str(v)) for k, v in obj.items() if k != "device"] + [(f"device.{k}", str(v)) for k, v in dev.items()]
    output.out.print(output.summary_table("idmbench info", rows))


def _report(result, as_json: bool, title: str) -> None:
    if as_json:
        output.print_json(result.as_json())
        return
    s = result.summary
    if getattr(s, "steps", None) is not None and hasattr(s, "direction_deg"):
        _report_planar(result, title)
        return
    rows = [
        ("samples", f"{s.samples} ({s.duration_s:.4f} s)"),
        ("net travel", output.fmt_m(s.net_travel_m)),
        ("mean step / cycle", f"{output.fmt_m(s.mean_step_m)} (net travel / {s.cycles} cycles)"),
        ("first step", output.fmt_m(s.first_step_m) if s.first_step_m is not None else "- (no full cycle)"),
        ("step pattern", (" / ".join(output.fmt_m(v) for v in s.step_pattern_m) + f" +- {output.fmt_m(s.step_std_m)} "
                          f"({len(s.step_pattern_m)}-cycle pattern after the first, slider at rest before each fast edge)")
         if s.step_pattern_m else "- (fewer than 3 cycles)"),
        ("faults", "; ".join(f"{f['what']} at tick {f['tick']} ({f['t_s']:.5f} s)" for f in result.faults) or "none"),
        ("recording", str(result.out) if result.out else "-"),
    ]
    if result.plot:
        rows.append(("plot", str(result.plot)))
    output.out.print(output.summary_table(title, rows))


def _report_planar(result, title: str) -> None:
    import math

    s = result.summary

    def pose(t) -> str:
        return f"dx {output.fmt_m(t[0])}, dy {output.fmt_m(t[1])}, dtheta {math.degrees(t[2]) * 1e3:.4g} mdeg"

    direction = s.direction_deg
    rows = [
        ("samples", f"{s.samples} ({s.duration_s:.4f} s)"),
        ("net motion", f"x {output.fmt_m(s.net[0])}, y {output.fmt_m(s.net[1])}, theta {math.degrees(s.net[2]) * 1e3:.4g} mdeg"),
        ("per cycle (mean)", pose(s.step_mean) + f" over {max(0, len(s.steps) - 1)} cycles after the first"),
        ("per cycle (spread)", pose(s.step_std)),
        ("first cycle (from rest)", pose(s.first_step)),
        ("direction of travel", "-" if direction is None else f"{direction:.2f} deg CCW from +x"),
        ("faults", "; ".join(f"{f['what']} at tick {f['tick']} ({f['t_s']:.5f} s)" for f in result.faults) or "none"),
        ("recording", str(result.out) if result.out else "-"),
    ]
    if result.camera is not None:
        rows.append(("camera", f"{result.camera['frames']} frames in {result.camera['out'] or '-'}"))
    if s.pattern:
        rows.insert(5, ("step pattern", " / ".join(f"({output.fmt_m(p[0])}, {output.fmt_m(p[1])})" for p in s.pattern)))
    if result.plot:
        rows.append(("plot", str(result.plot)))
    output.out.print(output.summary_table(title, rows))
